"""The project's error types and exit codes.

Every user-facing failure is a PentabotError with a message that says what was wrong and
what to do; the CLI prints it as one `error: <message>` line (no traceback) and exits with
the error's `exit_code`. The exit-code table (also in the README and `pentabot --help`):

    0    done
    1    failed: the command ran but could not do its job, or a check it makes failed
    2    usage error: a bad command line, or a bad input / config file (nothing was driven)
    3    safe stop: a run stopped on a fault (ball lost, NaN action, duty mismatch, board
         fault, serial link lost ...); the coils are off
    4    board or link unusable: no such port, not a serial port, busy, no answer, wrong
         firmware, the board is in fault before driving
    70   internal error: a bug (the traceback is printed; please report it)
    130  stopped by SIGINT (Ctrl-C); coils off
    143  stopped by SIGTERM; coils off
"""

from __future__ import annotations

import signal

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_SAFE_STOP = 3
EXIT_BOARD = 4
EXIT_INTERNAL = 70
EXIT_SIGINT = 128 + int(signal.SIGINT)    # 130
EXIT_SIGTERM = 128 + int(signal.SIGTERM)  # 143

EXIT_CODES: dict[int, str] = {
    EXIT_OK: "done",
    EXIT_FAILED: "failed: the command ran but could not do its job, or a check it makes failed",
    EXIT_USAGE: "usage error: bad command line, or a bad input or config file (nothing was driven)",
    EXIT_SAFE_STOP: "safe stop: a run stopped on a fault (ball lost, NaN action, duty mismatch, board fault, "
                    "link lost ...); coils off",
    EXIT_BOARD: "board or link unusable: no such port, not a serial port, busy, no answer, wrong firmware, "
                "board in fault",
    EXIT_INTERNAL: "internal error: a bug (traceback printed; please report it)",
    EXIT_SIGINT: "stopped by SIGINT (Ctrl-C); coils off",
    EXIT_SIGTERM: "stopped by SIGTERM; coils off",
}


def exit_code_table() -> str:
    """The exit-code table as the text of `pentabot --help`'s epilog."""
    return "\n".join(f"  {code:<4} {text}" for code, text in EXIT_CODES.items())


def signal_exit_code(signum: int) -> int:
    """The shell's convention: a process stopped by signal N exits 128 + N."""
    return 128 + int(signum)


class PentabotError(Exception):
    """Base class of all errors the CLI reports to the user as `error: <message>`."""

    exit_code = EXIT_FAILED


class ConfigError(PentabotError):
    """A config or scenario file is missing, malformed, or has a bad key or value."""

    exit_code = EXIT_USAGE


class UsageError(PentabotError):
    """The command line or an input file is wrong in a way the user can fix."""

    exit_code = EXIT_USAGE


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C's KeyboardInterrupt so every `finally` (coils off) runs."""

    signum = int(signal.SIGTERM)
