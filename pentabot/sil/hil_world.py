"""The wall-clock world of `pentabot hil`: the simulated ball in its own process, against the
wall clock, seen by a simulated camera that publishes its frames in shared memory, driven by the
duties the firmware actually applies.

    python -m pentabot.sil.hil_world --scenario 2d --frames /dev/shm/pb --duty-log DUTY.csv --epoch-s T0 --fps 100

Every tick (the physics sub-step, or the frame period if shorter) the world
  1. publishes the frames due (below), before this tick's work can delay them;
  2. advances the physics (pentabot.sim.physics) by the wall time elapsed since the last
     tick in one step, the coils at the time average of the duties the board applied during
     it (read from the board's log of applied duties: each change from the time it took effect);
  3. exposes a frame when the camera's clock says so (fps, on CLOCK_MONOTONIC), renders it
     (pentabot.sil.render_camera) and publishes it `latency` after that exposure time on the
     camera's clock, stamped with it (pentabot.host.shm_camera), as a camera delivers a frame
     after readout and transfer.
Under --realtime it keeps a CPU budget that leaves the board on its CPU what it needs.
Until the firmware first drives a coil the ball rests where it starts, held (as on a support
or in a hand) with the coils at the hold currents; from then on it is free.

On SIGTERM/SIGINT (or after --duration-s) it writes its record (--record NPZ): every
exposure (time, publication time, index, true position), every change of applied duty it saw,
and how late its ticks were. The first stdout line "ready" says the first frame is out.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from pentabot import cli_args as ca
from pentabot.errors import PentabotError
from pentabot.firmware.emulator import PWM_TOP
from pentabot.host.camera import parse_size
from pentabot.host.realtime import CpuBudget
from pentabot.host.shm_camera import SharedFrameWriter
from pentabot.model.field import hold_currents
from pentabot.model.scenario import load_scenario
from pentabot.sil.render_camera import RenderSettings, Renderer, rig_geometry
from pentabot.sim.physics import BallPhysics

MAX_STEP_S = 0.02   # a tick later than this is stepped as this long (and counted late): no explosion
MAX_BUDGET_SLEEP_S = 0.005   # the longest sleep at once for the CPU budget (a few frames, not a freeze)
# What the emulated board beside the world needs of their CPU: measured on this project's VM,
# the firmware emulator at 1 Mbaud took ~30 % of a CPU at 1,000 set_duties/s and ~7 % at 100/s
BOARD_ROOM_SHARE_1KHZ, BOARD_ROOM_SHARE_IDLE = 0.30, 0.05


def board_room_share(period_s: float) -> float:
    """The share of its CPU the world leaves the board at a control period (see above)."""
    return BOARD_ROOM_SHARE_IDLE + (BOARD_ROOM_SHARE_1KHZ - BOARD_ROOM_SHARE_IDLE) * min(1.0, 1e-3 / period_s)


class DutyLog:
    """Follows the board's log of applied duties (the emulator's --duty-log: a line
    't_s,d0,d1,d2,d3,d4,faults' per change, board time in s, signed PWM counts) as it grows.

    The log is written when a change is applied, so reading it tells the world exactly when
    each duty took effect; `epoch_s` (CLOCK_MONOTONIC at board time 0) puts that on the world's
    clock.
    """

    def __init__(self, path: str | Path, epoch_s: float, timeout_s: float = 5.0) -> None:
        deadline = time.perf_counter() + timeout_s
        while not Path(path).exists():
            if time.perf_counter() > deadline:
                raise PentabotError(f"the board's duty log {path} does not exist")
            time.sleep(0.01)
        self._fd = os.open(path, os.O_RDONLY)
        self._epoch_s = float(epoch_s)
        self._rest = b""

    def new_changes(self) -> list[tuple[float, np.ndarray]]:
        """The changes written since the last call: (monotonic time, counts (5,)), oldest first."""
        out = []
        while True:
            chunk = os.read(self._fd, 65536)
            if not chunk:
                break
            self._rest += chunk
        *lines, self._rest = self._rest.split(b"\n")
        for line in lines:
            parts = line.split(b",")
            if len(parts) != 7 or not parts[0][:1].isdigit():
                continue   # the header
            out.append((float(parts[0]) + self._epoch_s, np.array([int(p) for p in parts[1:6]])))
        return out

    def close(self) -> None:
        os.close(self._fd)


class HilWorld:
    """The ball, the coils and the camera of one simulated rig, on the wall clock."""

    def __init__(self, scenario, duties, writer: SharedFrameWriter, fps: float, latency_s: float,
                 seed: int = 0, start_pos_m: np.ndarray | None = None, noise: float = 3.0,
                 cpu_share: float | None = None) -> None:
        self.scenario = scenario
        self.duties = duties
        self.writer = writer
        self.frame_period_s = 1.0 / float(fps)
        self.latency_s = float(latency_s)
        self.rng = np.random.default_rng(seed)
        self.renderer = Renderer(rig_geometry(scenario, (writer.width, writer.height)), RenderSettings(noise=noise),
                                 self.rng)
        self.physics = BallPhysics(scenario, 1, seed=seed)
        self.start_m = np.asarray(scenario.workspace_center_m if start_pos_m is None else start_pos_m, float)
        hold, _ = hold_currents(self.start_m[None, :], scenario)
        self.physics.reset(None, self.start_m[None, :], None, hold)
        self.tick_s = min(float(scenario.substep_s), self.frame_period_s)
        self.released_at_s = float("nan")
        self.n_coils = int(scenario.n_coils)
        # the record
        self.exposures: list[tuple[float, float, int, np.ndarray]] = []   # (t_exp, t_pub, index, truth)
        self.duty_changes: list[tuple[float, np.ndarray]] = []
        self.tick_late_s: list[float] = []
        self.late_steps = 0
        # Under SCHED_FIFO the world shares its CPU's real-time cap with the board: past it the
        # kernel stops both for the rest of the second, and the board's watchdog trips. Within a
        # budget (host.realtime.CpuBudget) the world sleeps its debt instead: late frames, a
        # board that keeps running.
        self.budget = CpuBudget(cpu_share) if cpu_share else None

    def _advance(self, t_world: float, now: float, duty: np.ndarray,
                 changes: list[tuple[float, np.ndarray]]) -> np.ndarray:
        """Advance the ball from t_world to `now` in one physics step whose coils see the time
        average of the applied duties over it: `duty` until the first of `changes` (board time
        on the monotonic clock, oldest first), each change from its time on (one seen late, before
        t_world, from t_world). One step per tick is the simulator's own sub-step resolution, and
        one force evaluation per tick is what lets the world keep a 1 kHz camera on one core.
        Until the first non-zero duty the ball stays held. Returns the duty in force at `now`."""
        start, weighted, t_prev = t_world, np.zeros(self.n_coils), t_world
        for t_change, counts in changes:
            t_on = min(max(t_change, t_world), now)
            weighted += duty * (t_on - t_prev)
            t_prev = t_on
            duty = counts[: self.n_coils] / PWM_TOP
            self.duty_changes.append((t_change, counts))
            if not np.isfinite(self.released_at_s) and np.any(counts):
                self.released_at_s = start = t_on
                weighted[:] = 0.0
        dt = now - start
        if dt <= 0 or not np.isfinite(self.released_at_s):
            return duty
        weighted += duty * (now - t_prev)
        mean = weighted / dt
        if dt > MAX_STEP_S:
            self.late_steps += 1
            dt = MAX_STEP_S
        self.physics.step(mean[None, :], dt)
        return duty

    def run(self, duration_s: float, stop: list[bool], ready_out=None) -> None:
        """Tick until `duration_s` has passed (0: until stop[0] is set)."""
        t0 = time.perf_counter()
        t_world = t0
        next_tick = t0
        next_exposure = t0
        duty = np.zeros(self.n_coils)
        pending: deque[tuple[float, np.ndarray, float, int, np.ndarray]] = deque()
        index = 0
        announced = False
        wake = t0
        while not stop[0] and (duration_s <= 0 or time.perf_counter() - t0 < duration_s):
            now = time.perf_counter()
            self.tick_late_s.append(now - wake)   # how late this wake-up was
            # 0. frames due now go out first: this tick's physics and rendering would delay them
            announced = self._deliver(pending, announced, ready_out)
            # 1. physics up to now, with the duties the board applied meanwhile
            duty = self._advance(t_world, now, duty, self.duties.new_changes())
            t_world = now
            # 2. the camera: expose on its clock, deliver `latency` later
            if now >= next_exposure:
                truth = self.physics.pos_m[0].copy()
                # due `latency` after the exposure on the camera's clock (the grid), not after this
                # wake-up: a late wake would otherwise make each delivery wait for the next tick's work
                due = max(next_exposure + self.latency_s, now)
                pending.append((due, self.renderer.render(truth), now, index, truth))
                index += 1
                next_exposure += self.frame_period_s
                if next_exposure < now:   # the world fell behind by a whole frame: skip, on the grid
                    next_exposure += np.ceil((now - next_exposure) / self.frame_period_s) * self.frame_period_s
            announced = self._deliver(pending, announced, ready_out)
            # 3. sleep to the next event (a tick late by more than one is not made up)
            next_tick += self.tick_s
            if next_tick < time.perf_counter():
                next_tick = time.perf_counter()
            wake = min(next_tick, next_exposure, pending[0][0] if pending else next_tick)
            budget = self.budget
            debt = budget.debt_s() if budget is not None else 0.0
            if budget is not None and debt > 0:
                slept = min(debt, MAX_BUDGET_SLEEP_S)
                budget.note_sleep(slept)
                wake = max(wake, time.perf_counter() + slept)
            delay = wake - time.perf_counter()
            if delay > 0:
                time.sleep(delay)

    def _deliver(self, pending: deque, announced: bool, ready_out: Any) -> bool:
        """Publish the frames whose delivery time has come; returns whether "ready" was said."""
        while pending and pending[0][0] <= time.perf_counter():
            _, image, t_exp, i, truth = pending.popleft()
            t_pub = self.writer.publish(image, t_exp, i, truth)
            self.exposures.append((t_exp, t_pub, i, truth))
            if not announced and ready_out is not None:
                print("ready", file=ready_out, flush=True)
                announced = True
        return announced

    def save(self, path: str | Path) -> None:
        """Write the record (see the module docstring) as an .npz file."""
        ex = self.exposures
        dim = int(self.scenario.dim)
        np.savez(
            path,
            t_exposure_s=np.array([e[0] for e in ex]), t_published_s=np.array([e[1] for e in ex]),
            frame_index=np.array([e[2] for e in ex], dtype=np.int64),
            truth_m=np.array([e[3] for e in ex]).reshape(-1, dim),
            duty_t_s=np.array([d[0] for d in self.duty_changes]),
            duty_counts=np.array([d[1] for d in self.duty_changes]).reshape(-1, 5),
            tick_late_s=np.array(self.tick_late_s), late_steps=self.late_steps,
            budget_sleeps=self.budget.sleeps if self.budget else 0,
            budget_sleep_s=self.budget.slept_s if self.budget else 0.0,
            released_at_s=self.released_at_s, frame_period_s=self.frame_period_s, latency_s=self.latency_s,
            tick_s=self.tick_s,
        )


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="2d")
    p.add_argument("--period-ms", type=float, default=None, help="control period (sets the scenario's)")
    p.add_argument("--frames", required=True, help="shared frame buffer to publish into (a path in /dev/shm)")
    p.add_argument("--duty-log", required=True, help="the board's log of applied duties (emulator --duty-log)")
    p.add_argument("--epoch-s", type=float, required=True, help="CLOCK_MONOTONIC at board time 0, s")
    p.add_argument("--fps", type=float, default=100.0)
    p.add_argument("--latency-ms", type=float, default=10.0, help="exposure to delivery")
    p.add_argument("--size", default="640x480")
    p.add_argument("--duration-s", type=float, default=0.0, help="0: until SIGTERM")
    p.add_argument("--record", required=True, help="where to write the record (.npz)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--realtime", action="store_true", help="SCHED_FIFO (one notch above the host's) and locked memory")
    p.add_argument("--rt-priority", type=int, default=60)
    p.add_argument("--cpu", type=int, default=None, help="CPU to pin to with --realtime")
    p.add_argument("--cpu-share", type=ca.number(0, 1, lo_open=True), default=None,
                   help="with --realtime: keep under this share of a CPU (default: the real-time cap's share less the "
                        "board's room)")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m pentabot.sil.hil_world", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(p)
    args = p.parse_args(argv)
    stop = [False]

    def on_signal(*_: object) -> None:
        stop[0] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        scenario = load_scenario(args.scenario)
        if args.period_ms:
            scenario = scenario.with_overrides(control_period_s=args.period_ms * 1e-3)
        share = None
        if args.realtime:
            from pentabot.host.realtime import request_realtime

            rt = request_realtime(args.rt_priority, args.cpu)
            for line in rt.lines():
                print(f"world {line}", file=sys.stderr)
            cap = rt.cpu_budget_share()
            room = board_room_share(float(scenario.control_period_s))
            share = args.cpu_share or (max(0.1, cap - room) if cap is not None else None)
            if share is not None:
                print(f"world realtime: cpu budget {100 * share:.0f} % of a CPU ({100 * room:.0f} % kept for the "
                      "board on it)", file=sys.stderr)
        size = parse_size(args.size)
        writer = SharedFrameWriter(args.frames, size, frame_period_s=1.0 / args.fps)
        duties = DutyLog(args.duty_log, args.epoch_s)
        world = HilWorld(scenario, duties, writer, args.fps, args.latency_ms * 1e-3, seed=args.seed, cpu_share=share)
        try:
            world.run(args.duration_s, stop, ready_out=sys.stdout)
        finally:
            world.save(args.record)
            duties.close()
            writer.close()
    except PentabotError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
