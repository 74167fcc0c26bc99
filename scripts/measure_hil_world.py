"""What the wall-clock HIL world (pentabot.sil.hil_world) costs on its own: its CPU share, the
frames it got out and how late its ticks were, at a camera rate, with a board that changes the
duties every tick (as a 1 kHz loop does) and no host. `pentabot hil` runs it beside the board
on one CPU, so this share plus the board's must stay under the kernel's real-time cap (95 %).

    python scripts/measure_hil_world.py                       # 2D rig at 1 ms, 1000 fps, 320x240, 5 s
    python scripts/measure_hil_world.py --scenario 2d --fps 100 --size 640x480
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from pentabot import cli_args as ca
from pentabot.errors import PentabotError

from pentabot.host.camera import parse_size
from pentabot.host.shm_camera import SharedFrameWriter
from pentabot.model.scenario import load_scenario
from pentabot.sil.hil_world import HilWorld


class _EveryTick:
    """A board log with a new duty at every look (the last half tick ago), coils driven."""

    def new_changes(self) -> list[tuple[float, np.ndarray]]:
        return [(time.perf_counter() - 3e-4, np.array([300, -300, 0, 0, 0]))]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default="training/scenarios/2d_1ms.toml")
    p.add_argument("--fps", type=ca.number(0, 100_000, lo_open=True), default=1000.0)
    p.add_argument("--size", default="320x240", type=ca.text("--size", 20))
    p.add_argument("--seconds", type=ca.number(0, 3600, lo_open=True), default=5.0)
    args = p.parse_args()
    scenario = load_scenario(args.scenario)
    path = f"/dev/shm/pentabot-world-cost-{os.getpid()}"
    writer = SharedFrameWriter(path, parse_size(args.size), frame_period_s=1.0 / args.fps)
    try:
        world = HilWorld(scenario, _EveryTick(), writer, args.fps, 1.0 / args.fps, seed=0)
        cpu0, t0 = time.process_time(), time.perf_counter()
        world.run(args.seconds, [False])
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - t0
    finally:
        writer.close()
    late = np.array(world.tick_late_s) * 1e6
    print(f"world {args.scenario} {args.fps:g} fps {args.size}: {100 * cpu / wall:.1f} % of a CPU, "
          f"{len(world.exposures)} of {int(args.fps * wall)} frames out, tick lateness p50 {np.median(late):.0f} "
          f"p99 {np.percentile(late, 99):.0f} us, {world.late_steps} steps clamped, load {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    try:
        main()
    except PentabotError as exc:
        sys.exit(f"error: {exc}")
