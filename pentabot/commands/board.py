"""`pentabot board`: bring-up of a wired rig (or the emulator): info, duty, watch, stop, clear.

In the spirit of odrivetool: each subcommand opens the port, handshakes (refusing firmware
built from another protocol spec), does one thing, and leaves the coils off.
"""

from __future__ import annotations

import argparse

from pentabot import cli_args as ca
import math
import os
import signal
import sys
import time

from pentabot.errors import UsageError, signal_exit_code

PORT_ENV = "PENTABOT_PORT"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="board_command", metavar="ACTION")

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--port", default=os.environ.get(PORT_ENV), type=ca.SERIAL_PORT,
                       help=f"serial port of the board, auto (found by its USB id), or the pty `pentabot emulate` "
                            f"printed (default: ${PORT_ENV})")
        p.add_argument("--baud", type=ca.BAUD, default=115200, help="baud rate (default 115200; ignored by ptys)")
        p.add_argument("--timeout", type=ca.number(0, 600, lo_open=True, unit="s"), default=3.0,
                       help="seconds to wait for the identify answer (the Mega resets when the port opens)")

    p = sub.add_parser("info", help="print the board's identify answer and its counters")
    common(p)

    p = sub.add_parser("duty", help="drive the coils: D1..D5 in [-1, 1], held while the watchdog is fed, then zero")
    common(p)
    p.add_argument("duties", nargs="+", type=ca.number(-1.0, 1.0), metavar="D",
                   help="signed duty per channel in [-1, 1] (1 to 5 values; missing channels are 0)")
    p.add_argument("--hold", type=ca.number(0, ca.MAX_RUN_S, unit="s"), default=1.0, metavar="SECONDS",
                   help="how long to hold the duties, feeding the watchdog (default 1 s)")
    p.add_argument("--period-ms", type=ca.number(1, 1000, unit="ms"), default=20.0,
                   help="how often set_duties is resent while holding (default 20 ms; must beat the watchdog)")
    p.add_argument("--clear-fault", action="store_true",
                   help="clear any latched fault first (a comm_timeout left by the last session is always cleared)")

    p = sub.add_parser("watch", help="live telemetry lines until Ctrl-C (coils off on exit)")
    common(p)
    p.add_argument("--rate", type=ca.number(0.01, 1000, unit="lines/s"), default=10.0,
                   help="lines per second (default 10)")
    p.add_argument("--count", type=ca.integer(0, 10**9), default=0,
                   help="stop after this many lines (default 0: until Ctrl-C)")

    p = sub.add_parser("stop", help="emergency stop: every coil off and the fault latched")
    common(p)

    p = sub.add_parser("clear", help="clear latched faults (coils stay off until the next duty command)")
    common(p)


def run(args: argparse.Namespace) -> int:
    action = getattr(args, "board_command", None)
    if action is None:
        print("choose an action: info, duty, watch, stop, clear  (pentabot board --help)", file=sys.stderr)
        return 2
    if not args.port:
        raise UsageError(f"no port given: pass --port PORT (e.g. /dev/ttyACM0, or the path `pentabot emulate` "
                         f"printed) or set ${PORT_ENV}")
    if args.timeout <= 0:
        raise UsageError(f"--timeout must be positive, got {args.timeout}")
    if action == "duty":
        _check_duty_args(args)
    if action == "watch" and not args.rate > 0:
        raise UsageError(f"--rate must be positive, got {args.rate}")

    from pentabot.host.link import BoardLink
    from pentabot.host.port_discovery import resolve_port

    link = BoardLink(resolve_port(args.port), args.baud, handshake_timeout_s=args.timeout, auto_reconnect=False)
    ident = link.connect()
    try:
        print(_identity_line(ident, args.port))
        return {"info": _info, "duty": _duty, "watch": _watch, "stop": _stop, "clear": _clear}[action](link, args)
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (pentabot.errors.Terminated)
        _coils_off(link)
        signum = int(getattr(exc, "signum", signal.SIGINT))
        print(f"interrupted by {signal.Signals(signum).name}: coils off", file=sys.stderr)
        return signal_exit_code(signum)
    finally:
        link.close()


def _check_duty_args(args: argparse.Namespace) -> None:
    if len(args.duties) > 5:
        raise UsageError(f"at most 5 duties (one per channel), got {len(args.duties)}")
    for i, d in enumerate(args.duties):
        if not math.isfinite(d) or abs(d) > 1.0:
            raise UsageError(f"duty D{i + 1} = {d} is outside [-1, 1] (1 = full drive, the sign is the direction)")
    if not (math.isfinite(args.hold) and args.hold >= 0):
        raise UsageError(f"--hold must be a number of seconds >= 0, got {args.hold}")
    if not 1.0 <= args.period_ms <= 1000.0:
        raise UsageError(f"--period-ms must be in 1..1000, got {args.period_ms}")


def _identity_line(ident, port: str) -> str:
    from pentabot.host.link import reset_cause_names

    causes = ",".join(reset_cause_names(ident.reset_cause)) or "none"
    return (f"{port}: Pentabot firmware {ident.firmware_major}.{ident.firmware_minor}.{ident.firmware_patch} "
            f"(build 0x{ident.build_id:08x}), protocol {ident.protocol_major}.{ident.protocol_minor} "
            f"spec 0x{ident.spec_hash:08x}; reset cause: {causes}")


def _coils_off(link) -> bool:
    """Best effort: zero duties and confirm (True); the board's watchdog covers a dead link."""
    from pentabot.host.link_errors import LinkError

    try:
        return bool(link.connected and link.stop())
    except LinkError:
        return False


def _info(link, args: argparse.Namespace) -> int:
    ident = link.identity
    print(f"  channels {ident.channels}, PWM {ident.pwm_frequency_hz} Hz with top {ident.pwm_top} "
          f"({ident.pwm_top + 1} steps)")
    print(f"  watchdog timeout {ident.watchdog_timeout_ms} ms, telemetry period {ident.telemetry_period_ms} ms, "
          f"duty limit {ident.duty_limit} counts ({ident.duty_limit / max(ident.pwm_top, 1):.3f} of full)")
    sample = link.wait_telemetry(1.0, request=True)
    m = sample.msg
    print(f"  uptime {m.uptime_ms / 1e3:.3f} s, worst loop {m.worst_loop_us} us, last seq {m.last_seq}")
    print("  applied duty: " + " ".join(f"{d:+.4f}" for d in sample.applied_duty))
    print(f"  faults: {', '.join(sample.fault_names()) or 'none'} (0x{m.faults:04x})")
    print(f"  board counters: good frames {m.good_frames}, crc errors {m.crc_errors}, framing errors "
          f"{m.framing_errors}, unknown messages {m.unknown_messages}, rx overruns {m.overruns}, "
          f"clamped {m.clamped}, tx dropped {m.tx_dropped}")
    for line in link.link_stats().lines():
        print(f"  host: {line}")
    return 0


def _duty(link, args: argparse.Namespace) -> int:
    from pentabot.host.link_errors import BoardFaultError

    cleared = link.prepare_to_drive(clear_any=args.clear_fault)
    if cleared:
        print(f"cleared latched fault(s): {', '.join(cleared)}")
    duties = list(args.duties) + [0.0] * (5 - len(args.duties))
    period_s = args.period_ms / 1e3
    watchdog_s = link.identity.watchdog_timeout_ms / 1e3
    if period_s >= watchdog_s:
        raise UsageError(f"--period-ms {args.period_ms:g} does not beat the board's watchdog "
                         f"({link.identity.watchdog_timeout_ms} ms): use a shorter period")
    try:
        sample = link.set_duties_and_wait(duties, timeout_s=0.5)
        print("applied: " + " ".join(f"{d:+.4f}" for d in sample.applied_duty)
              + f"  (counts {list(sample.msg.applied)})")
        if sample.faults:
            raise BoardFaultError(sample.faults, sample.fault_names(), "after set_duties")
        t_end = time.monotonic() + args.hold
        t_next = time.monotonic() + period_s
        t_print = time.monotonic() + 1.0
        while time.monotonic() < t_end:
            time.sleep(max(0.0, min(t_next, t_end) - time.monotonic()))
            if time.monotonic() >= t_end:
                break
            link.set_duties(duties)
            t_next += period_s
            link.check_fault("while holding")
            link.check_applied()  # another writer, a replay or a reset board: stop
            if time.monotonic() >= t_print:
                t_print += 1.0
                s = link.latest_telemetry()
                print(f"holding: {s.line()}" if s else "holding")
    finally:
        confirmed = _coils_off(link)
    print("coils off: " + ("confirmed" if confirmed else "not confirmed (the board's watchdog switches them off)"))
    return 0


def _watch(link, args: argparse.Namespace) -> int:
    period_s = 1.0 / args.rate
    n = 0
    try:
        t_next = time.monotonic()
        while args.count <= 0 or n < args.count:
            sample = link.wait_telemetry(1.0, request=True)
            print(sample.line(), flush=True)
            n += 1
            t_next += period_s
            time.sleep(max(0.0, t_next - time.monotonic()))
    finally:
        # watch commands nothing; switch off only what someone else left on, so an idle
        # board is not armed (and then tripped) by the zero command
        last = link.latest_telemetry()
        if last is None or not last.coils_off:
            _coils_off(link)
    return 0


def _stop(link, args: argparse.Namespace) -> int:
    from pentabot.host.link import fault_names

    ack = link.emergency_stop()
    print(f"emergency stop: every coil off; faults now {', '.join(fault_names(ack.faults)) or 'none'}. "
          "Run `pentabot board clear` (or `board duty ... --clear-fault`) to drive again")
    return 0


def _clear(link, args: argparse.Namespace) -> int:
    from pentabot.host.link import fault_names

    before = link.wait_telemetry(1.0, request=True)
    ack = link.clear_fault()
    print(f"cleared: {', '.join(before.fault_names()) or 'no fault was latched'}; faults now "
          f"{', '.join(fault_names(ack.faults)) or 'none'}; coils stay off until the next duty command")
    return 0
