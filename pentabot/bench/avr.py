"""`pentabot bench avr`: figures of the real AVR firmware in simavr, next to the figures the
README recorded before the protocol-2 firmware (issue 10), all in simulated time (CPU cycles
at 16 MHz), so a loaded machine changes the wall time only.

Per UART baud rate it builds the image, has the harness feed set_duties frames at a fixed
rate (in simulated time) and reads back what the board received, applied and acknowledged:
the cycles each set_duties costs (PASS_DEFINITION in avr_stream: the main-line pass from
the frame complete in the RX ring to its ack queued, the interrupts of its bytes, and the
all-in awake cycles above idle), frame-to-PWM latency, and the highest rate without a lost
command or reply. Then continuous garbage at 1 Mbaud, a hung main loop (cut-off time), and a
watchdog reset behind the stock Mega bootloader (reset cause, recovery time), and how fast
simavr itself runs the image (simulated / wall time, idle and at 1 kHz).
"""

from __future__ import annotations

import argparse
import subprocess
from pathlib import Path

from pentabot import cli_args as ca
from pentabot.errors import PentabotError

BAUDS = (115200, 500000, 1000000)
RATES_HZ = (250.0, 500.0, 750.0, 1000.0, 1250.0, 1500.0, 2000.0, 2500.0, 3000.0, 3500.0, 4000.0, 5000.0)

# Before (issue 10, protocol 1: telemetry per command, C CRC, Arduino micros, no ISR cut-off).
BEFORE = {
    "set_duties pass": "~15,000 cycles (worst main loop 15.4k-17.6k at 115200)",
    "frame -> OCR p50": "2,978 cycles",
    "lossless rate": "~750/s at 1 and 2 Mbaud; replies dropped above ~213/s at 115200",
    "garbage 1 Mbaud": "58 % of the bytes lost",
    "hung loop": "coils on for 64 ms (until the hardware watchdog), any timeout",
    "bootloader reset": "reset_cause 0; recovery 0.84 s",
}
# The previous session's protocol-2 firmware (main at e7f7c2a, never sleeping, C ISRs, virtual
# HAL), measured with this bench's definitions at 500 kBd / 1 Mbaud, 1 kHz.
PREVIOUS = {
    "set_duties pass": "p50 2,839 / 2,804 main-line cycles (3,417-4,134 as that session counted: the "
                       "whole main-loop pass, interrupts included)",
    "ISR per frame": "RX 1,360 (85 a byte), UDRE 1,175 (47 a byte)",
    "frame -> OCR p50": "1,300 / 1,159 cycles",
    "CPU awake": "100 % (busy loop, no sleep)",
    "lossless rate": "2,000/s at 500 kBd and 1 Mbaud (2,500 failed); 250/s at 115200",
    "simavr speed": "0.12-0.54x real time, loaded machine (0.55x idle, quiet)",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options: frames per run, the baud rates, skipping the build, a quick run."""
    parser.add_argument("--frames", type=ca.integer(10, 100_000), default=300,
                        help="set_duties frames per run (default 300)")
    parser.add_argument("--bauds", type=ca.integer(9600, 2_000_000, unit="Bd"), nargs="+", default=list(BAUDS),
                        help="UART baud rates to build and measure (one over 1 %% off at 16 MHz fails to build)")
    parser.add_argument("--no-build", action="store_true", help="use the images already built")
    parser.add_argument("--quick", action="store_true", help="fewer frames, skip the bootloader run")
    parser.add_argument("--profile", type=ca.integer(0, 10**10, unit="cycles"), default=None, metavar="CYCLES",
                        help="also print where the awake cycles go, by function, in main-loop passes of at "
                             "least CYCLES cycles (a pass runs from one D13 toggle to the next, its sleep "
                             "included; 0: all) at 1 Mbaud, 1 kHz")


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


def _pct(values: list[int], q: float) -> float:
    import numpy as np

    return float(np.percentile(values, q)) if values else float("nan")


def _profile(frames: int, min_pass: int) -> list[tuple[str, float]]:
    import tempfile

    from pentabot.firmware.avr_stream import BOOT_MS, elf_for_baud, set_duties_stream
    from pentabot.firmware.simavr import SimavrProcess, profile_by_function

    data, _ = set_duties_stream(frames)
    elf = elf_for_baud(1000000)
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        (tmp / "s.bin").write_bytes(data)
        sim = SimavrProcess(elf, duration_ms=BOOT_MS + frames + 30, realtime=False, inject_path=tmp / "s.bin",
                            inject_period_us=1000.0, profile_path=tmp / "p.txt", profile_min_pass=min_pass)
        sim.start()
        sim.wait(600)
        sim.stop()
        return profile_by_function(tmp / "p.txt", elf)


def simavr_speed(sim_ms: float = 2000.0) -> tuple[float, float]:
    """Simulated / wall time of the unpaced harness on the 1 Mbaud image: idle, and with
    set_duties at 1 kHz (the HIL path's load); from the harness's own summary."""
    import tempfile

    from pentabot.firmware.avr_stream import BOOT_MS, elf_for_baud, set_duties_stream
    from pentabot.firmware.simavr import SimavrProcess

    ratios = []
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        for n in (0, int(sim_ms)):
            (tmp / "s.bin").write_bytes(set_duties_stream(n)[0] if n else b"")
            sim = SimavrProcess(elf_for_baud(1000000), duration_ms=BOOT_MS + sim_ms, realtime=False,
                                inject_path=tmp / "s.bin", inject_period_us=1000.0, summary_path=tmp / "sum.json")
            sim.start()
            sim.wait(600)
            s = sim.stop() or {}
            ratios.append(s.get("sim_s", 0.0) / max(s.get("wall_s", 1.0), 1e-9))
    return ratios[0], ratios[1]


def run(args: argparse.Namespace) -> int:
    """Build, measure, print the figures."""
    from tqdm import tqdm

    from pentabot.errors import UsageError
    from pentabot.firmware.avr_stream import (
        bootloader_watchdog_reset, elf_for_baud, garbage_stream, highest_lossless_rate, hung_loop_cutoff,
        run_stream, stream_set_duties,
    )
    from pentabot.firmware.simavr import CPU_HZ, STOCK_MEGA_BOOTLOADER

    from pentabot.firmware.avr_stream import PASS_DEFINITION, all_in_cycles, idle_awake_fraction

    frames = 100 if args.quick else args.frames
    if frames < 10:
        raise UsageError(f"--frames must be at least 10, got {frames}")
    if not args.no_build:
        from pentabot.firmware.build import make

        make("simavr", tools=("make", "avr-g++"))
        for baud in args.bauds:
            make("avr", tools=("make", "avr-g++"), PENTABOT_BAUD=baud)
    size = image_size(elf_for_baud(args.bauds[0]))
    print(f"AVR image: flash {size['flash_bytes']} bytes ({100 * size['flash_bytes'] / 253952:.1f}% of 248 KiB), "
          f"RAM {size['ram_bytes']} bytes static ({100 * size['ram_bytes'] / 8192:.1f}% of 8 KiB)")
    print("all figures in simulated time (16 MHz cycles); the harness feeds the frames itself, unpaced")
    us = 1e6 / CPU_HZ
    rows = []
    progress = tqdm(args.bauds, desc="baud rates", unit="baud", leave=False)
    for baud in progress:
        idle = idle_awake_fraction(baud)
        r = stream_set_duties(frames, 1000.0, baud)
        best, _ = highest_lossless_rate(baud, list(RATES_HZ), n=frames)
        rows.append((baud, r, best, idle))
    print(f"\n{'baud':>8} {'1 kHz lossless':>15} {'pass p50 / max':>15} {'RX ISR':>7} {'UDRE ISR':>9} "
          f"{'all-in':>7} {'frame->OCR':>11} {'awake idle/1k':>14} {'highest lossless':>17}")
    for baud, r, best, idle in rows:
        sd = r.set_duties_pass_cycles
        print(f"{baud:>8} {'yes' if r.lossless else f'no ({r.acks}/{r.frames_fed})':>15} "
              f"{_pct(sd, 50):>7.0f} / {max(sd, default=0):<5} {_pct(r.rx_isr_cycles, 50):>7.0f} "
              f"{_pct(r.tx_isr_cycles, 50):>9.0f} {all_in_cycles(r, idle):>7.0f} "
              f"{_pct(r.frame_to_ocr_cycles, 50):>11.0f} "
              f"{100 * idle:>6.1f}%/{100 * r.awake_fraction:>5.1f}% {f'{best:.0f}/s' if best else 'none':>17}")
    print("  cycles per set_duties at 1 kHz (p50 over the frames; 16 MHz): " + PASS_DEFINITION)
    print(f"  rates tried: {', '.join(f'{x:.0f}' for x in RATES_HZ)}/s (stops at the first loss); the 24-byte "
          f"ack alone takes 0.24 ms of line time at 1 Mbaud (4,166/s), the 16-byte command 1.39 ms at 115200")

    garbage = run_stream(garbage_stream(20000), 1000000, 0.0, 240.0, frames_fed=0)
    g = garbage.telemetry
    print(f"\ngarbage at 1 Mbaud: 20,000 random bytes back to back: overruns {g.overruns if g else '?'}, "
          f"frames dropped (framing + crc) {g.framing_errors + g.crc_errors if g else '?'}")
    for timeout_ms in (10, 100):
        h = hung_loop_cutoff(timeout_ms)
        print(f"hung main loop, watchdog timeout {timeout_ms} ms: coils off {h.coils_off_ms:.2f} ms after the last "
              f"applied command (goal <= timeout + 2 ms; 20 ms loop-hang check), board reset "
              f"{h.reset_after_hang_ms:.1f} ms after the hang")
    if not args.quick and STOCK_MEGA_BOOTLOADER.exists():
        b = bootloader_watchdog_reset()
        cause = b.reset_causes[-1] if b.reset_causes else "?"
        print(f"stock stk500v2 bootloader: power-on to firmware {b.power_on_boot_ms:.1f} ms; after a watchdog reset "
              f"reset_cause {cause} (8 = watchdog), recovery {b.recovery_ms:.1f} ms")

    speed = simavr_speed()
    print(f"simavr speed (unpaced, this machine now): idle {speed[0]:.1f}x real time, 1 kHz set_duties at "
          f"1 Mbaud {speed[1]:.1f}x (simulated / wall seconds)")

    print("\nbefore (issue 10, protocol 1):")
    for k, v in BEFORE.items():
        print(f"  {k:<18} {v}")
    print("previous session (protocol 2, commit e7f7c2a):")
    for k, v in PREVIOUS.items():
        print(f"  {k:<18} {v}")
    if args.profile is not None:
        print(f"\nawake time in passes of >= {args.profile} cycles at 1 Mbaud, 1 kHz, by function "
              f"({us * 1000:.1f} ns a cycle; sleep not counted):")
        for name, share in _profile(frames, args.profile)[:12]:
            print(f"  {100 * share:5.1f}%  {name}")
    return 0
