"""The one command-line tool, `pentabot`, with subcommands.

Each subcommand lives in `pentabot/commands/<module>.py` and exposes
`add_arguments(parser)` (cheap: no heavy imports) and `run(args) -> int`.
Modules are imported when their command is parsed, so `pentabot --help` stays fast.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import signal
import sys
import traceback

from pentabot.errors import (EXIT_INTERNAL, EXIT_USAGE, PentabotError, Terminated, exit_code_table,
                             signal_exit_code)

# name -> (module under pentabot.commands, one-line help). Order is the order in --help.
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("demo", "the whole stack closed in software: sim + camera + vision + policy + emulated firmware"),
    "run": ("run", "the control loop on a rig (or on the emulator): camera -> vision -> policy -> board"),
    "daemon": ("daemon", "the long-running host service: board + camera owner, local API, web dashboard"),
    "board": ("board", "bring-up of a wired rig: info, duty, watch, stop"),
    "flash": ("flash", "build and upload the Arduino Mega firmware"),
    "hil": ("hil", "wall-clock hardware-in-the-loop: simulated ball and camera, emulated board, unchanged run"),
    "emulate": ("emulate", "run the firmware's portable core on this PC behind a pseudo-terminal"),
    "calibrate": ("calibrate", "fit the camera's pixel-to-workspace mapping and save it"),
    "plot": ("plot", "draw trajectory and error figures from a telemetry log (CSV or MCAP)"),
    "log": ("log", "run logs: convert CSV <-> MCAP (Foxglove, PlotJuggler)"),
    "identify": ("identify", "system identification: a rig's field gains, coil lag, weight, drag, latency from a log"),
    "area": ("area", "controllable-region analysis (paper Fig. 3)"),
    "scale": ("scale", "the scaling-law calculator (control radius ~ moment^(2/7))"),
    "bench": ("bench", "benchmarks: control accuracy, env throughput, codec, link latency"),
    "train": ("train", "train a policy (PPO for 2D, SAC for 3D) with the three-phase curriculum"),
    "sweep": ("sweep", "many training runs (seeds x hyperparameters) on Ray: one table with 95 % intervals"),
    "export": ("export", "export a trained run to ONNX with normalization inside the graph"),
    "card": ("card", "a shipped policy's card as a recipe: its training config file, the command to reproduce it"),
    "experiments": ("experiments", "run the paper's experiments and write a report with figures"),
}

EPILOG = """\
typical session:
  pentabot demo                         # simulated closed loop, out of the box
  pentabot area --out out/area          # controllable region, paper Fig. 3
  pentabot bench control --scenario 2d --controller model
  pentabot train --scenario 2d --algo ppo --steps-per-phase 200000
  pentabot export runs/<run> --out my2d.onnx
  pentabot emulate                      # prints a /dev/pts/N to open like a board
  pentabot board info --port /dev/ttyACM0

Run `pentabot <command> --help` for each command's options.

exit codes (every command):
""" + exit_code_table() + "\n"


class Parser(argparse.ArgumentParser):
    """argparse with a one-line error: `pentabot run: error: argument --x: ...` and exit 2.

    Subparsers inherit the class, so every command and subcommand reports bad values alike.
    """

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")
        raise SystemExit(EXIT_USAGE)


def first_positional(argv: list[str]) -> str | None:
    """The first word of argv that is not an option: the (sub)command a user asked for."""
    return next((a for a in argv if not a.startswith("-")), None)


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    """Build the parser; only the subcommand named in argv has its module imported.

    A command module whose own subcommands import modules lazily (bench, board) gets the
    words after its name through `add_arguments(parser, rest)` when it accepts two arguments.
    """
    parser = Parser(
        prog="pentabot",
        description="Maglev-Pentabot: firmware, host, simulator and RL training for a magnetic levitation rig.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    from pentabot import __version__

    parser.add_argument("--version", action="version", version=f"pentabot {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    wanted = first_positional(argv)
    for name, (module, help_text) in COMMANDS.items():
        # argparse %-formats a subcommand's help: a literal "95 %" in a one-liner must not break --help
        p = sub.add_parser(
            name, help=help_text.replace("%", "%%"), description=help_text,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        if name == wanted:
            mod = importlib.import_module(f"pentabot.commands.{module}")
            if mod.add_arguments.__code__.co_argcount >= 2:
                mod.add_arguments(p, argv[argv.index(name) + 1 :])
            else:
                mod.add_arguments(p)
            p.set_defaults(_run=mod.run)
    return parser


def walk_parsers() -> list[tuple[list[str], argparse.ArgumentParser]]:
    """Every (sub)command's parser with its words, e.g. (["bench", "control"], parser).

    Imports every command module (and every lazily-registered subcommand, such as bench's),
    so tests can check each option of each command; `pentabot` itself is ([], parser).
    """
    out: list[tuple[list[str], argparse.ArgumentParser]] = []

    def subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                return dict(action.choices)
        return {}

    def visit(words: list[str]) -> None:
        root = build_parser(words)
        parser = root
        for w in words:
            parser = subparsers(parser)[w]
        out.append((words, parser))
        for name in subparsers(parser):
            visit([*words, name])

    visit([])
    return out


def _raise_terminated(signum: int, frame: object) -> None:
    raise Terminated()


def main(argv: list[str] | None = None) -> int:
    """Entry point of `pentabot`; returns the process exit code (table: pentabot.errors).

    Argument errors exit 2 from the parser; a PentabotError prints one line and exits with
    its `exit_code`; SIGINT/SIGTERM unwind like Ctrl-C (every `finally` switches the coils
    off) and exit 130/143; anything else is a bug: traceback, exit 70.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        parser = build_parser(argv)
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a usage error already printed
        return int(exc.code or 0) if not isinstance(exc.code, str) else EXIT_USAGE
    if not getattr(args, "_run", None):
        parser.print_help()
        return 0 if args.command is None else EXIT_USAGE
    old_term = None
    if signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, None):
        try:
            old_term = signal.signal(signal.SIGTERM, _raise_terminated)
        except ValueError:  # not the main thread
            old_term = None
    try:
        return int(args._run(args) or 0)
    except PentabotError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return int(getattr(exc, "exit_code", 1))
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM as Terminated
        signum = int(getattr(exc, "signum", signal.SIGINT))
        print(f"interrupted by {signal.Signals(signum).name}: coils off", file=sys.stderr)
        return signal_exit_code(signum)
    except BrokenPipeError:  # the reader of our output went away (`pentabot ... | head`): no traceback
        with contextlib.suppress(OSError, ValueError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at exit's flush
        return signal_exit_code(signal.SIGPIPE)
    except Exception:
        traceback.print_exc()
        print("internal error: this is a bug in pentabot; please report it with the traceback above",
              file=sys.stderr)
        return EXIT_INTERNAL
    finally:
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)


if __name__ == "__main__":
    sys.exit(main())
