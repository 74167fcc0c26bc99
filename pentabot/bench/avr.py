"""`pentabot bench avr`: figures of the real AVR firmware: flash and RAM of the build, and, in
simavr, the worst main-loop pass and the time from a set_duties frame's last byte to the PWM
registers, in CPU cycles (16 MHz) of simulated time.

The host streams set_duties frames with changing duties; the harness stamps the cycle at which
each frame's delimiter finished arriving (USART0 receive-complete) and every OCR write, and
the D13 loop heartbeat's toggles give the pass lengths.
"""

from __future__ import annotations

import argparse

from pentabot import cli_args as ca
import subprocess
import tempfile
import time
from pathlib import Path

from pentabot.errors import PentabotError



def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options: how many frames, their spacing, the UART baud rate of the build."""
    parser.add_argument("--frames", type=ca.integer(1, 1_000_000), default=100,
                        help="set_duties frames to send (default 100)")
    parser.add_argument("--period-ms", type=ca.number(0.1, 1000, unit="ms"), default=10.0,
                        help="host send period in wall ms (default 10, the control period)")
    parser.add_argument("--baud", type=int, default=115200, choices=(115200, 1000000),
                        help="UART0 baud rate of the build (default 115200)")
    parser.add_argument("--no-build", action="store_true", help="use the images already built")
    parser.add_argument("--profile", type=ca.integer(0, 10**10, unit="cycles"), default=None, metavar="CYCLES",
                        help="also print where main-loop passes of at least CYCLES cycles spend their time "
                             "(0: all passes)")


def image_size(elf: Path) -> dict[str, int]:
    """Flash (.text + .data) and RAM (.data + .bss + .noinit) of an AVR ELF image, in bytes."""
    out = subprocess.run(["avr-size", "-A", str(elf)], capture_output=True, text=True)
    if out.returncode != 0:
        raise PentabotError(f"avr-size failed on {elf}: {out.stderr.strip()} (install binutils-avr)")
    sec = {}
    for line in out.stdout.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith(".") and parts[1].isdigit():
            sec[parts[0]] = int(parts[1])
    return {
        "flash_bytes": sec.get(".text", 0) + sec.get(".data", 0),
        "ram_bytes": sec.get(".data", 0) + sec.get(".bss", 0) + sec.get(".noinit", 0),
    }


def _percentile(values: list[int], q: float) -> float:
    s = sorted(values)
    if not s:
        return float("nan")
    k = (len(s) - 1) * q
    lo = int(k)
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (k - lo)


def latencies(events, frames, limit_cycles: int = 64_000) -> tuple[list[int], list[int]]:
    """Cycles from each set_duties frame's last byte to its first and to its last OCR write.

    A write belongs to a frame when it stores the value that frame commands on that channel
    (|duty| - 1; 0 for off) and is the first such write after the frame's last byte, so frames
    that queue up behind a long main-loop pass are charged the wait they really saw.
    """
    import bisect

    from pentabot import protocol as proto

    by_ch: dict[int, list[tuple[int, int]]] = {}
    for e in events:
        if e.kind == "ocr":
            by_ch.setdefault(e.args[0], []).append((e.cycle, e.args[1]))
    cycles = {ch: [c for c, _v in w] for ch, w in by_ch.items()}
    first, last = [], []
    prev = (0,) * proto.CHANNELS
    for cycle, _seq, msg in frames:
        if not isinstance(msg, proto.SetDuties):
            continue
        hits = []
        for ch, (d, p) in enumerate(zip(msg.duties, prev, strict=True)):
            if d == p:
                continue  # unchanged: the firmware writes nothing
            want = abs(d) - 1 if d else 0
            writes = by_ch.get(ch, [])
            i = bisect.bisect_right(cycles.get(ch, []), cycle)
            while i < len(writes) and writes[i][0] - cycle <= limit_cycles and writes[i][1] != want:
                i += 1
            if i < len(writes) and writes[i][0] - cycle <= limit_cycles:
                hits.append(writes[i][0] - cycle)
        prev = msg.duties
        if hits:
            first.append(min(hits))
            last.append(max(hits))
    return first, last


def run(args: argparse.Namespace) -> int:
    """Build, measure, print the figures."""
    import serial

    from pentabot import protocol as proto
    from pentabot.firmware.simavr import (
        BUILD, CPU_HZ, SimavrProcess, elf_symbol, frames_received, profile_by_function, read_events,
    )

    avr_dir = BUILD / ("avr" if args.baud == 115200 else f"avr-{args.baud}")
    if not args.no_build:
        from pentabot.firmware.build import make

        for target in ("avr", "simavr"):
            make(target, BUILD, tools=("make", "avr-g++"), PENTABOT_BAUD=args.baud)
    elf = avr_dir / "pentabot.elf"
    size = image_size(elf)
    print(f"AVR image {elf}")
    print(f"  flash  {size['flash_bytes']:7d} bytes  ({100 * size['flash_bytes'] / 253952:.1f}% of 248 KiB usable)")
    print(f"  RAM    {size['ram_bytes']:7d} bytes  ({100 * size['ram_bytes'] / 8192:.1f}% of 8 KiB; stack not counted)")

    with tempfile.TemporaryDirectory() as tmp:
        sim = SimavrProcess(
            elf,
            events_path=Path(tmp) / "events.txt",
            summary_path=Path(tmp) / "summary.json",
            stack_from=elf_symbol(elf, "_end"),
            profile_path=Path(tmp) / "profile.txt" if args.profile is not None else None,
            profile_min_pass=args.profile or 0,
        )
        sim.start()
        worst_fw_us = 0
        naks: dict[int, int] = {}
        faults = 0

        def note(msg) -> None:
            nonlocal worst_fw_us, faults
            if isinstance(msg, proto.Telemetry):
                worst_fw_us = max(worst_fw_us, msg.worst_loop_us)
                faults |= msg.faults
            elif isinstance(msg, proto.Nak):
                naks[msg.code] = naks.get(msg.code, 0) + 1

        try:
            ser = serial.Serial(sim.port, args.baud, timeout=0.01)
            dec = proto.FrameDecoder()
            deadline = time.monotonic() + 30
            while not any(isinstance(m, proto.Telemetry) for _s, m in dec.feed(ser.read(256))):
                if time.monotonic() > deadline:
                    raise PentabotError("the simavr firmware sent no telemetry within 30 s")
            for i in range(args.frames):
                duty = 100 + (i * 37) % 1800
                ser.write(proto.encode(proto.SetDuties(duties=(duty, -duty, duty // 2, 0, 1999 - duty)), i & 0xFF))
                t_next = time.monotonic() + args.period_ms / 1000
                while time.monotonic() < t_next:
                    for _s, m in dec.feed(ser.read(256)):
                        note(m)
            time.sleep(0.05)
            for _s, m in dec.feed(ser.read(4096)):
                note(m)
            # Stopping the stream trips the watchdog by design; that fault is not the run's.
            ser.close()
        finally:
            summary = sim.stop()
        events = read_events(Path(tmp) / "events.txt")
        profile = profile_by_function(Path(tmp) / "profile.txt", elf) if args.profile is not None else []
    frames = frames_received(events)
    first, last = latencies(events, frames)
    n_sd = sum(isinstance(f[2], proto.SetDuties) for f in frames)
    if summary is None or not first:
        raise PentabotError("the simavr run produced no measurements")
    us = 1e6 / CPU_HZ
    print(
        f"simavr run: {summary['sim_s']:.3f} s simulated in {summary['wall_s']:.3f} s wall "
        f"({summary['sim_s'] / summary['wall_s']:.2f}x real time), {n_sd}/{args.frames} set_duties frames received at "
        f"{args.baud} baud"
    )
    print(f"  main loop  passes {summary['loop_passes']}, mean {summary['loop_mean_cycles']:.0f} cycles "
          f"({summary['loop_mean_cycles'] * us:.1f} us), worst {summary['loop_max_cycles']} cycles "
          f"({summary['loop_max_cycles'] * us:.1f} us); firmware's own worst_loop_us {worst_fw_us}")
    if naks or faults:
        print(f"  note: the board reported faults 0x{faults:04x} and NAKs {naks} while the frames streamed "
              "(a host stalled past the watchdog timeout?): frames refused in fault have no latency")
    stack = summary.get("stack_max_bytes", -1)
    print(f"  stack      deepest {stack} bytes; static + stack = {size['ram_bytes'] + stack} of 8192 bytes")
    for name, vals in (("first OCR write", first), ("last OCR write ", last)):
        print(f"  frame last byte -> {name}: p50 {_percentile(vals, 0.5):.0f}  p99 {_percentile(vals, 0.99):.0f}  "
              f"max {max(vals)} cycles  (p50 {_percentile(vals, 0.5) * us:.1f} us)  over {len(vals)} frames")
    if args.profile is not None:
        print(f"  time in passes of >= {args.profile} cycles, by function:")
        for name, share in profile[:12]:
            print(f"    {100 * share:5.1f}%  {name}")
    return 0
