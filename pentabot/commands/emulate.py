"""`pentabot emulate`: run the firmware's portable core on this PC behind a pseudo-terminal.

The first line printed is the device path; open it like a board, e.g.
`pentabot board info --port /dev/pts/7`. Ctrl-C stops it (coils off).
"""

from __future__ import annotations

import argparse

from pentabot import cli_args as ca


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the emulated board (pacing, fault injection, side channels)."""
    parser.add_argument("--baud", type=ca.PACED_BAUD, default=0,
                        help="pace bytes at this baud rate, both directions (0 = unpaced; default)")
    parser.add_argument("--drop-rate", type=ca.PROBABILITY, default=0.0, metavar="P",
                        help="drop each received byte with probability P")
    parser.add_argument("--corrupt-rate", type=ca.PROBABILITY, default=0.0, metavar="P",
                        help="flip one bit of each received byte with probability P")
    parser.add_argument("--seed", type=ca.SEED, default=0, help="seed of the fault injection (default 0)")
    parser.add_argument("--stall-at-ms", type=ca.integer(0, 86_400_000, unit="ms"), default=None, metavar="T",
                        help="stall the main loop once, T ms after start")
    parser.add_argument("--stall-ms", type=ca.integer(0, 3_600_000, unit="ms"), default=0, metavar="M",
                        help="length of that stall in ms (the watchdog trips if M > its timeout)")
    parser.add_argument("--hw-watchdog-ms", type=ca.integer(0, 60_000, unit="ms"), default=0, metavar="N",
                        help="emulate the AVR hardware watchdog: reset after a loop pass of N ms (0 = off)")
    parser.add_argument("--duty-log", default=None, type=ca.output_file("--duty-log"), metavar="PATH",
                        help="write a CSV of every change of applied duty (t_s, counts per channel, faults)")
    parser.add_argument("--control", default=None, type=ca.output_file("--control socket"), metavar="PATH",
                        help="UNIX socket answering 'duties', 'stall MS', 'quit'")
    parser.add_argument("--link", default=None, type=ca.output_file("--link"), metavar="PATH",
                        help="also make PATH a symlink to the pty (a stable name)")
    parser.add_argument("--report-spec", default=None,
                        type=ca.text("--report-spec", 40, r"\d{1,3}\.\d{1,3}:[0-9a-fA-F]{1,8}"),
                        metavar="MAJOR.MINOR:HASH",
                        help="answer identify as firmware of another spec (hex hash), to test a host's refusal")


def run(args: argparse.Namespace) -> int:
    """Build the emulator if needed and run it in the foreground."""
    import subprocess

    from pentabot.firmware.build import emulator_binary
    from pentabot.firmware.emulator import EmulatorError, EmulatorOptions
    from pentabot.errors import UsageError

    report = None
    if args.report_spec is not None:
        try:
            version, spec_hash = args.report_spec.split(":")
            major, minor = version.split(".")
            report = (int(major), int(minor), int(spec_hash, 16))
        except ValueError:
            raise UsageError(
                f"--report-spec wants MAJOR.MINOR:HEXHASH (e.g. 2.0:deadbeef), got {args.report_spec!r}"
            ) from None
    try:
        options = EmulatorOptions(
            baud=args.baud, drop_rate=args.drop_rate, corrupt_rate=args.corrupt_rate, seed=args.seed,
            stall_ms=args.stall_ms, stall_at_ms=args.stall_at_ms, hw_watchdog_ms=args.hw_watchdog_ms,
            report_spec=report,
        )
        argv = options.argv(duty_log=args.duty_log, control=args.control, link=args.link)
    except EmulatorError as exc:
        raise UsageError(str(exc)) from None
    binary = emulator_binary()
    proc = subprocess.Popen([str(binary), *argv])
    try:
        return proc.wait()
    except KeyboardInterrupt:
        proc.terminate()
        proc.wait()
        return 0
