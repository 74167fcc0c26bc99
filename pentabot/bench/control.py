"""`pentabot bench control`: one controller on a fixed, seeded target sequence in the
simulator (pentabot.sim.closed_loop), scored with the paper's metrics beside the paper's figures,
and the controller's own compute time per control period (what it costs a host's cycle);
or a sweep of camera noise or latency."""

from __future__ import annotations

import argparse

from pentabot import cli_args as ca
from pathlib import Path
from typing import Any

NOISE_SWEEP_MM = (0.0, 0.1, 0.2, 0.5, 1.0)
LATENCY_SWEEP_FRAMES = (0, 1, 2, 3)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of `pentabot bench control` (cheap: no heavy imports)."""
    p.add_argument("--scenario", default="2d", type=ca.SCENARIO,
                   help="2d, 3d, transport or a scenario .toml (default 2d)")
    p.add_argument("--controller", default="model", type=ca.CONTROLLER,
                   help="pid, model or POLICY.onnx (default model)")
    p.add_argument("--seed", type=ca.SEED, default=0, help="seed of the target sequence and the camera noise")
    p.add_argument("--switches", type=ca.integer(1, 10000), default=20, help="number of target switches (default 20)")
    p.add_argument("--dwell-s", type=ca.number(0.05, 3600, unit="s"), default=3.0,
                   help="time each target is held, s (default 3)")
    p.add_argument("--laps", type=ca.number(0.01, 1000), default=2.0,
                   help="laps of the continuous path (transport; default 2)")
    p.add_argument("--noise-mm", type=ca.number(0, 100, unit="mm"), default=None,
                   help="camera position noise, mm (default: the scenario's)")
    p.add_argument("--latency-frames", type=ca.integer(0, 100), default=None,
                   help="camera latency, frames (default: the scenario's)")
    p.add_argument("--sweep", choices=("noise", "latency"), default=None,
                   help=f"run a sweep: noise {list(NOISE_SWEEP_MM)} mm or latency {list(LATENCY_SWEEP_FRAMES)} frames")
    p.add_argument("--gains", default=None, type=ca.input_file("gains file", text=True),
                   help="gains file for pid/model (default pentabot/model/controllers/gains.toml)")
    p.add_argument("--out", default=None, type=ca.output_dir("output folder"),
                   help="output folder for the figure and CSV (default out/bench/SCENARIO_CONTROLLER)")
    p.add_argument("--no-figure", action="store_true", help="skip the trajectory figure")


def run(args: argparse.Namespace) -> int:
    """Run the bench (or a sweep), print the table(s), write the figure and CSV."""
    from pentabot.errors import UsageError
    from pentabot.model.results import report, sweep_table
    from pentabot.sim.closed_loop import run_bench

    if args.noise_mm is not None and not 0.0 <= args.noise_mm <= 10.0:
        raise UsageError(f"--noise-mm must be within [0, 10], got {args.noise_mm}")
    if args.latency_frames is not None and not 0 <= args.latency_frames <= 20:
        raise UsageError(f"--latency-frames must be within [0, 20], got {args.latency_frames}")
    if args.laps <= 0:
        raise UsageError(f"--laps must be > 0, got {args.laps}")
    label = Path(args.controller).stem if args.controller.endswith(".onnx") else args.controller
    out = Path(args.out) if args.out else Path("out") / "bench" / f"{Path(args.scenario).stem}_{label}"
    common: dict[str, Any] = dict(
        seed=args.seed, switches=args.switches, dwell_s=args.dwell_s, path_laps=args.laps, gains_path=args.gains
    )
    noise_m = None if args.noise_mm is None else args.noise_mm * 1e-3

    if args.sweep:
        from tqdm import tqdm

        points: list[tuple[str, dict[str, Any]]]
        if args.sweep == "noise":
            points = [(f"{v:g} mm", dict(noise_m=v * 1e-3, latency_frames=args.latency_frames)) for v in NOISE_SWEEP_MM]
        else:
            points = [(f"{v} frame(s)", dict(noise_m=noise_m, latency_frames=v)) for v in LATENCY_SWEEP_FRAMES]
        results = []
        for lab, kw in tqdm(points, desc=f"{args.sweep} sweep", leave=False):
            results.append((lab, run_bench(args.scenario, args.controller, **common, **kw)))
        r0 = results[0][1]
        print(
            f"bench control sweep ({args.sweep}): scenario {r0.scenario}, controller {r0.controller}, seed {args.seed}"
        )
        print(sweep_table(results, args.sweep))
        return 0

    from pentabot.model.controllers.factory import make_controller
    from pentabot.sim.closed_loop import _resolve

    scn = _resolve(args.scenario, noise_m, args.latency_frames)
    timed = TimedController(make_controller(args.controller, scn, args.gains))
    res = run_bench(scn, timed, **common)
    print(report(res))
    print(timed.summary())
    csv = res.to_csv(out / "run.csv")
    written = [str(csv)]
    if not args.no_figure:
        from pentabot.extras import MissingExtraError

        try:
            written.append(str(res.plot(out / "trajectory.png")))
        except MissingExtraError as exc:  # the figure is extra: the figures above are the result
            print(f"no figure: {exc}")
    print("wrote " + ", ".join(written))
    return 0


class TimedController:
    """A controller with the time of each `act` call recorded (everything else forwarded): the
    compute a host's cycle spends in it, here without the camera or the link. Both the CPU time
    of the calling thread (the cost, whatever else the machine runs) and the wall time (that
    plus the time the thread was kept off its CPU: on a loaded machine much more)."""

    def __init__(self, controller: Any) -> None:
        self.inner = controller
        self.act_s: list[float] = []
        self.act_cpu_s: list[float] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def act(self, inp: Any) -> Any:
        import time

        c0, t0 = time.thread_time(), time.perf_counter()
        out = self.inner.act(inp)
        self.act_s.append(time.perf_counter() - t0)
        self.act_cpu_s.append(time.thread_time() - c0)
        return out

    def summary(self) -> str:
        """One line: p50 / p99 / max of `act`, µs, CPU and wall, over the periods run, with the load."""
        import os

        import numpy as np

        if not self.act_s:
            return "controller compute: no periods run"

        def stats(values: list[float]) -> str:
            t = np.asarray(values) * 1e6
            return f"p50 {np.percentile(t, 50):.0f} / p99 {np.percentile(t, 99):.0f} / max {t.max():.0f} us"

        return (f"controller compute per period ({self.inner.name}, {len(self.act_s)} periods): CPU "
                f"{stats(self.act_cpu_s)}, wall {stats(self.act_s)} "
                f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs)")
