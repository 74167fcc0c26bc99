"""`pentabot bench latency`: the host's per-cycle latency budget on 640x480 frames, one core.

The loop, and its link's reader thread, run pinned to one CPU; the firmware emulator (the
board, not the host's work) on the others where there are any.

Frames are rendered by the simulated camera beforehand (rendering is the camera's work, not
the host's) and replayed as a camera delivers them, one every `--period-ms` on the wall clock
(default 1 ms, the period the aim is for); the control loop runs as `pentabot run` does, each
cycle started by a frame's arrival, and times detection, estimation, observation, controller
inference, and encode + write of set-duties to the firmware emulator's pty (its watchdog at
500 ms, as in lock step: the board's timeout is not what is measured). Prints p50/p99/max per
stage and the total, against a p99 aim of 500 µs, with the deadline figures and the load
average. `--realtime` asks for what `run --realtime` asks for and says what it got.

`--spin-us N` (as `run --spin-us`): the loop sleeps until N µs before each frame is due and
polls for it from there. Several values with `--repeats R` measure them interleaved (A B A B
...: a shared machine's load drifts alike for all), each setting's figures the median over the
repeats of each run's p50 and p99, with its ratio to the first setting.
"""

from __future__ import annotations

import argparse
import os
import time

from pentabot import cli_args as ca
from typing import Any

import numpy as np

from pentabot.sil.steal_monitor import read_steal_s, steal_note, steal_taken_s

AIM_S = 500e-6   # the host's share of a 1 ms period: the rest is the link, the board and margin


class FrameReplay:
    """A CameraSource that replays recorded frames in a loop (benchmarks, log replays).

    `read()` gives the next frame at once; `wait_frame()` as a camera with `frame_period_s`
    delivers them: frame i arrives at t0 + i * period on the wall clock (t0: the first call),
    stamped with that time, so a loop synced to frame arrival waits for it.
    """

    def __init__(self, frames: list[Any], size: tuple[int, int], frame_period_s: float = 0.01) -> None:
        self.frames = frames
        self.size = size
        self.frame_period_s = float(frame_period_s)
        self._i = 0
        self._t0: float | None = None

    def open(self) -> None:
        self._i = 0
        self._t0 = None

    def close(self) -> None:
        pass

    def _frame(self, i: int, t_s: float) -> Any:
        from pentabot.host.camera import Frame

        f = self.frames[i % len(self.frames)]
        return Frame(f.image, t_s, i, f.truth_m)

    def read(self) -> Any:
        self._i += 1
        return self._frame(self._i, self._i * self.frame_period_s)

    def wait_frame(self, after_index: int | None, not_before: float, until: float) -> Any:
        """The newest frame due by max(now, not_before) if it is not `after_index`, else the next
        one, sleeping until it is due; None when that is after `until`."""
        import math
        import time

        now = time.perf_counter()
        if self._t0 is None:
            self._t0 = now - self._i * self.frame_period_s
        i = int(math.floor((max(now, not_before) - self._t0) / self.frame_period_s))
        if i == after_index:
            i += 1
        due = max(self._t0 + i * self.frame_period_s, not_before)
        if due > until:
            if until > now:   # a poll (until <= now) returns at once, no system call
                time.sleep(until - now)
            return None
        if due > now:
            time.sleep(due - now)
        self._i = i
        return self._frame(i, self._t0 + i * self.frame_period_s)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="2d", type=ca.SCENARIO, help="2d or 3d (default 2d)")
    p.add_argument("--controller", default=None, type=ca.CONTROLLER,
                   help="pid, model or POLICY.onnx (default: shipped policy, else model)")
    p.add_argument("--cycles", type=ca.integer(1, 10**7), default=2000, help="timed cycles (default 2000)")
    p.add_argument("--period-ms", type=ca.number(0.0, 100.0), default=1.0,
                   help="control period, one replayed camera frame per period (default 1 ms); 0: cycles back to "
                        "back, no waiting (warm caches: the host's work alone)")
    p.add_argument("--camera-size", default="640x480", type=ca.CAMERA_SIZE, help="frame size WxH (default 640x480)")
    p.add_argument("--all-cores", action="store_true", help="do not pin the process to one core")
    p.add_argument("--realtime", action="store_true",
                   help="as `run --realtime`: SCHED_FIFO, one CPU, locked memory where permitted (printed)")
    p.add_argument("--spin-us", type=ca.SPIN_US, nargs="+", default=[0.0], metavar="N",
                   help=ca.SPIN_HELP + "; several values: each measured in turn, interleaved over --repeats")
    p.add_argument("--repeats", type=ca.integer(1, 1000), default=1,
                   help="runs of --cycles per --spin-us value, interleaved (default 1)")


SKIP = 20   # warm-up cycles left out of every figure
RT_CAP_WARN = 0.9   # the loop's CPU share above which the kernel's real-time cap (95 %) is near
STAGES = (("detect", "detection"), ("estimate", "estimation"), ("observe", "observation"), ("infer", "inference"),
          ("send", "encode + write (+ack)"), ("total", "total"))


def run(args: argparse.Namespace) -> int:
    import cv2

    from pentabot.host.calibration import calibrate_with_balls
    from pentabot.host.camera import parse_size
    from pentabot.sil.sim_camera import SimCamera
    from pentabot.host.control_loop import LOCKSTEP_WATCHDOG_MS, ControlLoop, LoopConfig
    from pentabot.sil.demo import default_controller
    from pentabot.errors import UsageError
    from pentabot.firmware.emulator import EmulatorProcess
    from pentabot.host.estimator import VisionPipeline
    from pentabot.host.link import BoardLink
    from pentabot.host.session import latency_table, stage_times_s
    from pentabot.model.controllers.factory import make_controller
    from pentabot.model.scenario import load_scenario
    from pentabot.model.targets import target_sequence

    paced = args.period_ms > 0
    board_cpus: set[int] = set()   # where the emulator runs when not on the loop's CPU
    spins = [float(v) for v in args.spin_us]
    if not paced and any(spins):
        raise UsageError("--spin-us needs a paced loop (--period-ms > 0): back to back nothing is waited for")
    if paced and max(spins) >= args.period_ms * 1e3:
        raise UsageError(f"--spin-us {max(spins):g} must be shorter than the {args.period_ms:g} ms period")
    budget_share = None
    if args.realtime:
        from pentabot.host.realtime import request_realtime

        rt = request_realtime()
        for line in rt.lines():
            print(line)
        budget_share = rt.cpu_budget_share()
    elif not args.all_cores and hasattr(os, "sched_setaffinity"):
        cpus = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpus[0]})
        # the emulated board is not the host's work: on a rig it is another chip. On the loop's
        # CPU (it inherited the pinning) each frame written woke it there, and its run landed
        # in the loop's stages (7-12 % of that CPU at 1 kHz)
        board_cpus = set(cpus[1:])
    cv2.setNumThreads(1)
    scn = load_scenario(args.scenario)
    size = parse_size(args.camera_size)
    spec = args.controller or default_controller(scn.name, scn.control_period_s)
    controller = make_controller(spec, scn)
    cam = SimCamera(scn, seed=1, size=size)
    calibration = calibrate_with_balls(SimCamera(scn, seed=2, size=size), scn)
    # A slow random walk of the ball so the tracking window follows a moving target.
    pts = target_sequence(scn, 8, seed=0)
    walk = np.concatenate([np.linspace(a, b, 50) for a, b in zip(pts[:-1], pts[1:], strict=True)])
    frames = [cam.grab(p, i * 0.01) for i, p in enumerate(walk)]
    period_s = args.period_ms * 1e-3 if paced else scn.control_period_s
    replay = FrameReplay(frames, size, frame_period_s=period_s)
    center = np.asarray(scn.workspace_center_m, float)
    runs: list[tuple[float, Any, float]] = []   # (spin_us, LoopResult, loop CPU time / wall time)
    steal0, wall0_all = read_steal_s(), time.monotonic()
    with EmulatorProcess() as emu, BoardLink(emu.port) as link:
        if board_cpus and emu.pid is not None:
            os.sched_setaffinity(emu.pid, board_cpus)
        else:
            board_cpus = set()
        # the board's own watchdog is not what this measures: on a busy machine the emulator (at
        # the normal scheduler here) can be kept from its pty for longer than a rig's 100 ms
        link.configure(watchdog_timeout_ms=LOCKSTEP_WATCHDOG_MS)
        for _ in range(args.repeats):
            for spin_us in spins:
                # the last run left the board armed: disarm it (a lone comm_timeout cleared, any other
                # fault refused), or the next run's first cycle (it also solves for the hold
                # currents, ~0.7 s on a loaded machine) outlasts the watchdog before its first command
                link.prepare_to_drive()
                link.clear_fault()
                replay.open()
                vision = VisionPipeline(replay, calibration, scn)
                config = LoopConfig(period_s=period_s, duration_s=args.cycles * period_s, realtime=paced,
                                    lost_frames_limit=10**9, workspace_margin_m=1.0, spin_s=spin_us * 1e-6,
                                    cpu_budget_share=budget_share)
                loop = ControlLoop(scn, vision, controller, link, lambda t: center, config)
                _replay_ignores_commands(vision)
                cpu0, wall0 = time.thread_time(), time.perf_counter()
                result = loop.run()
                share = (time.thread_time() - cpu0) / max(time.perf_counter() - wall0, 1e-9)
                runs.append((spin_us, result, share))
    where = "SCHED_FIFO if granted" if args.realtime else ("all cores" if args.all_cores else "one core")
    if board_cpus:
        where += f" (the emulated board on CPU {', '.join(map(str, sorted(board_cpus)))})"
    pacing = f"at {args.period_ms:g} ms, " if paced else "back to back, "
    result = runs[-1][1]
    print(f"bench latency: scenario {scn.name}, {size[0]}x{size[1]} frames, controller {controller.name}, "
          f"{result.cycles} cycles ({result.reason.value}) {pacing}"
          f"{'synced to frame arrival' if result.frame_synced else 'not waiting for frames'}, {where}"
          + (f", spin {spins[0]:g} us" if paced and len(spins) == 1 else ""))
    for _, r, _ in runs:
        if r.reason.is_fault:
            print(f"  stopped early: {r.message}")
            break
    if len(runs) == 1:
        print(latency_table(result, skip=SKIP))
        if paced:
            print(f"  deadlines: {result.overruns} overruns (command later than frame + period), {result.late_frames} "
                  f"late frames in {result.cycles} cycles")
        print(f"  loop thread CPU: {100 * runs[0][2]:.0f} % of the wall time")
        if budget_share is not None:
            print(f"  cpu budget {100 * budget_share:.1f} %: {result.budget_sleeps} sleeps after a cycle, "
                  f"{result.budget_sleep_s * 1e3:.1f} ms in all")
    else:
        print(compare_table(runs, spins))
    if max(share for _, _, share in runs) > RT_CAP_WARN:
        print(f"  warning: the loop took over {100 * RT_CAP_WARN:.0f} % of its CPU: at SCHED_FIFO the kernel stops it "
              "for the rest of a second once it passes 95 % (sched_rt_runtime_us); spin less")
    stolen = steal_note(steal_taken_s(steal0, read_steal_s()), time.monotonic() - wall0_all)
    if stolen is not None:
        print(f"  {stolen}")
    load = f"on this machine now, load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs"
    for spin in spins:
        p99s = [np.percentile(v, 99) for s, r, _ in runs
                if s == spin and (v := stage_times_s(r, "total", SKIP)).size]
        if not p99s:
            which = f" with spin {spin:g} us" if len(spins) > 1 else ""
            if any(r.reason.is_fault for s, r, _ in runs if s == spin):
                print(f"  no cycles measured{which}: every run stopped early (see above)")
            else:
                # a cycle with no new frame has no total (frame arrival -> command): nothing to time
                print(f"  no total measured{which}: after the {SKIP} warm-up cycles every frame came late (the "
                      "cycles outlast the period); try a longer --period-ms or a lighter --controller")
            continue
        p99 = float(np.median(p99s))
        which = f" with spin {spin:g} us" if len(spins) > 1 else ""
        print(f"  total p99 {p99 * 1e6:.0f} us{which} against the {AIM_S * 1e6:.0f} us aim "
              f"({'met' if p99 < AIM_S else 'not met'} {load})")
    return 0


def _replay_ignores_commands(vision: Any) -> None:
    """The replayed ball does not respond to the commands: a controller's commanded acceleration
    (what the loop hands a model-based controller's tracker, `accel_source`) is still computed
    each frame, as on a rig (its cost is the host's), but the tracker gets zero instead. Fed the
    real one, its prediction leaves the replayed ball and the model's force near a coil feeds
    that back (`--controller model` ended "out of the workspace at 1e11 mm")."""
    source = vision.accel_source
    if source is None:
        return

    def accel_not_acting() -> np.ndarray | None:
        accel = source()
        return None if accel is None else np.zeros_like(accel)

    vision.accel_source = accel_not_acting


def compare_table(runs: list[tuple[float, Any, float]], spins: list[float]) -> str:
    """Per stage and --spin-us setting: the median over repeats of each run's p50 and p99 (µs),
    and their ratio to the first setting's; then deadlines and the loop's CPU share."""
    from pentabot.host.session import stage_times_s

    def med(spin: float, key: str, q: float) -> float:
        # a run stopped early may have no cycles; a late frame's cycle has no detection (NaN)
        vals = [np.percentile(v, q) for s, r, _ in runs if s == spin and (v := stage_times_s(r, key, SKIP)).size]
        return float(np.median(vals)) * 1e6 if vals else float("nan")

    n_rep = sum(1 for s, _, _ in runs if s == spins[0])
    head = f"  {'stage':<22}" + "".join(f"{f'spin {s:g}: p50/p99':>22}" for s in spins)
    if len(spins) > 1:
        head += "".join(f"{f'ratio {s:g}/{spins[0]:g}':>18}" for s in spins[1:])
    lines = [f"  medians over {n_rep} interleaved runs per setting (us)", head]
    for key, label in STAGES:
        base50, base99 = med(spins[0], key, 50), med(spins[0], key, 99)
        row = f"  {label:<22}" + "".join(f"{f'{med(s, key, 50):.0f} / {med(s, key, 99):.0f}':>22}" for s in spins)
        row += "".join(f"{f'{med(s, key, 50) / base50:.2f} / {med(s, key, 99) / base99:.2f}':>18}"
                       for s in spins[1:])
        lines.append(row)
    for s in spins:
        mine = [(r, sh) for sp, r, sh in runs if sp == s]
        over = sum(r.overruns for r, _ in mine)
        late = sum(r.late_frames for r, _ in mine)
        cycles = sum(r.cycles for r, _ in mine)
        cpu = float(np.median([sh for _, sh in mine]))
        lines.append(f"  spin {s:g} us: {over} overruns, {late} late frames in {cycles} cycles; "
                     f"loop thread CPU {100 * cpu:.0f} % of the wall time")
    return "\n".join(lines)
