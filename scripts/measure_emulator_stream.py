"""The firmware emulator's CPU at a steady stream of set_duties (as a control loop sends them),
and what the link saw: every command acknowledged, and the round trips. `pentabot hil` runs the
emulator beside the world on one CPU, and the world's CPU budget leaves it this much.

    python scripts/measure_emulator_stream.py              # 1,000 set_duties/s at 1 Mbaud, 3 s
    python scripts/measure_emulator_stream.py --rate 100
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from pentabot import cli_args as ca
from pentabot.errors import PentabotError
from pentabot.firmware.emulator import EmulatorProcess
from pentabot.host.link import BoardLink


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rate", type=ca.number(0, 100_000, lo_open=True), default=1000.0, help="set_duties per second")
    p.add_argument("--baud", type=ca.BAUD, default=1_000_000)
    p.add_argument("--seconds", type=ca.number(0, 3600, lo_open=True), default=3.0)
    args = p.parse_args()
    with EmulatorProcess(baud=args.baud) as emu, BoardLink(emu.port, baud=args.baud) as link:
        link.prepare_to_drive()
        stat = f"/proc/{emu.pid}/stat"
        ticks = os.sysconf("SC_CLK_TCK")

        def cpu_s() -> float:
            fields = Path(stat).read_text().rsplit(")", 1)[1].split()
            return (int(fields[11]) + int(fields[12])) / ticks   # utime + stime

        cpu0, t0, k = cpu_s(), time.perf_counter(), 0
        while time.perf_counter() - t0 < args.seconds:
            link.set_duties([0.2, -0.2, 0.0, 0.0, 0.0] if k % 2 else [0.1, -0.1, 0.0, 0.0, 0.0])
            k += 1
            delay = t0 + k / args.rate - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
        wall = time.perf_counter() - t0
        share = (cpu_s() - cpu0) / wall
        time.sleep(0.3)   # the last acknowledgements
        lines = link.link_stats().lines()
    print(f"emulator at {args.rate:g} set_duties/s, {args.baud} Bd: {100 * share:.1f} % of a CPU, load "
          f"{os.getloadavg()[0]:.2f}")
    for line in lines:
        if line.startswith(("set_duties", "round trip")):
            print(f"  link: {line}")


if __name__ == "__main__":
    try:
        main()
    except PentabotError as exc:
        sys.exit(f"error: {exc}")
