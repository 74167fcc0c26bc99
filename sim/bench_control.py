"""`pentabot bench control`: one controller on a fixed, seeded target sequence in the simulator,
scored with the paper's metrics (sim/metrics.py) beside the paper's figures.

The closed loop is the one the host runs, state-level: physics (sim/physics.py) -> camera model
with latency and noise (sim/sensor.py, whose velocity estimator the host shares) ->
ObservationBuilder -> controller -> duty -> physics. Multi-target scenarios get
`switches` targets in the inner 80% of the workspace, each held `dwell_s` (sim/targets.py);
a scenario with target_mode "path" (transport) follows its continuous reference path.
The ball starts at rest (at the workspace centre, or at the path's first waypoint) with the
coils at the hold currents; the first switch is the move from there to the first target.
`run_bench()` is the API that tests, training's periodic evaluation and the experiments call.
Top-level imports stay light: the CLI imports this module to build its parser.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

    from pentabot.sim.metrics import RunMetrics

# The paper's figures (SPEC §6), printed beside ours; None where the paper gives no number.
PAPER = {
    "2d": {"rel_error": (0.05, 0.0608), "speed_mm_s": 62.0},
    "3d": {"rel_error": None, "speed_mm_s": 96.0},
    "transport": {"rel_error": None, "speed_mm_s": None},
}
NOISE_SWEEP_MM = (0.0, 0.1, 0.2, 0.5, 1.0)
LATENCY_SWEEP_FRAMES = (0, 1, 2, 3)
AXES = ("x", "y", "z")


@dataclass
class BenchResult:
    """One closed-loop run: the samples (one per control period, taken before acting) and metrics."""

    scenario: str
    controller: str
    seed: int
    mode: str  # "switch" (multi-target) or "path" (continuous reference)
    dwell_s: float
    noise_m: float
    latency_frames: int
    extent_m: "np.ndarray"  # (D,) workspace extent per axis
    t_s: "np.ndarray"  # (T,)
    pos_m: "np.ndarray"  # (T, D) true ball position
    meas_m: "np.ndarray"  # (T, D) camera measurement the controller saw
    target_m: "np.ndarray"  # (T, D)
    duty: "np.ndarray"  # (T, C) commanded duty
    current_a: "np.ndarray"  # (T, C) coil currents
    contact: "np.ndarray"  # (T,) bool: the ball touched a wall during the step
    metrics: "RunMetrics"
    wall_s: float  # wall-clock time of the loop
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def sim_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if len(self.t_s) > 1 else 0.0

    @property
    def contact_steps(self) -> int:
        return int(self.contact.sum())

    def summary(self) -> dict[str, float]:
        """Flat figures (SI plus mm/s) for tables, logs and training's evaluation."""
        m = self.metrics
        out = {f"rel_error_{AXES[i]}": float(m.rel_error[i]) for i in range(len(m.rel_error))}
        out.update(
            mean_speed_mm_s=m.mean_speed_m_s * 1e3,
            median_settle_s=m.median_settle_time_s,
            mean_overshoot=m.mean_overshoot,
            success_rate=m.success_rate,
            time_in_band=m.time_in_band,
            contact_steps=float(self.contact_steps),
        )
        return out

    def to_csv(self, path: str | Path) -> Path:
        """Write the run as CSV: t_s, target/pos/meas per axis (m), duty and current per coil, contact."""
        import numpy as np

        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        dim, n_coils = self.pos_m.shape[1], self.duty.shape[1]
        names = ["t_s"]
        for what in ("target", "pos", "meas"):
            names += [f"{what}_{AXES[i]}_m" for i in range(dim)]
        names += [f"duty_{i}" for i in range(n_coils)] + [f"current_{i}_a" for i in range(n_coils)] + ["contact"]
        data = np.column_stack(
            [self.t_s, self.target_m, self.pos_m, self.meas_m, self.duty, self.current_a, self.contact.astype(float)]
        )
        np.savetxt(p, data, delimiter=",", header=",".join(names), comments="", fmt="%.7g")
        return p

    def plot(self, path: str | Path) -> Path:
        """Trajectory figure like the paper's Fig. 8/10: position and target per axis, error per axis,
        and the ball's path in the plane of the first and last axis for the first two switches."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        dim = self.pos_m.shape[1]
        fig, axs = plt.subplots(2, dim + 1, figsize=(4.2 * (dim + 1), 6.0), squeeze=False)
        t = self.t_s
        for i in range(dim):
            ax = axs[0, i]
            ax.plot(t, self.target_m[:, i] * 1e3, "k--", lw=1.0, label="target")
            ax.plot(t, self.pos_m[:, i] * 1e3, "C0", lw=1.2, label="ball")
            ax.set_title(f"({chr(65 + i)}) {AXES[i]} position")
            ax.set_ylabel("mm")
            ax.legend(loc="upper right", fontsize=7)
            ax = axs[1, i]
            err = (self.pos_m[:, i] - self.target_m[:, i]) * 1e3
            band = 0.05 * self.extent_m[i] * 1e3
            ax.plot(t, err, "C3", lw=1.0)
            ax.axhspan(-band, band, color="0.85", zorder=0)
            ax.set_title(f"({chr(65 + dim + i)}) {AXES[i]} error (rel. mean {self.metrics.rel_error[i]:.3f})")
            ax.set_ylabel("mm")
            ax.set_xlabel("t (s)")
        # Paths of the first two switches (the paper's Fig. 8E/F), horizontal axis x, vertical the last axis.
        for row, k in enumerate((0, 1)):
            ax = axs[row, dim]
            sw = self.metrics.switches
            if k < len(sw):
                a, b = sw[k].start, sw[k].end
                ax.plot(self.pos_m[a:b, 0] * 1e3, self.pos_m[a:b, -1] * 1e3, "C0", lw=1.2)
                ax.plot(self.pos_m[a, 0] * 1e3, self.pos_m[a, -1] * 1e3, "o", color="C0", ms=4)
                ax.plot(self.target_m[a, 0] * 1e3, self.target_m[a, -1] * 1e3, "k*", ms=9)
                ax.set_title(f"({chr(65 + 2 * dim + row)}) switch {k + 1} path")
            else:
                ax.plot(self.pos_m[:, 0] * 1e3, self.pos_m[:, -1] * 1e3, "C0", lw=1.0)
                ax.plot(self.target_m[:, 0] * 1e3, self.target_m[:, -1] * 1e3, "k--", lw=1.0)
                ax.set_title(f"({chr(65 + 2 * dim + row)}) path")
            ax.set_xlabel("x (mm)")
            ax.set_ylabel(f"{AXES[dim - 1]} (mm)")
            ax.set_aspect("equal", adjustable="datalim")
        fig.suptitle(f"{self.scenario} / {self.controller}: seed {self.seed}, noise {self.noise_m * 1e3:.2f} mm, "
                     f"latency {self.latency_frames} frame(s)")
        fig.tight_layout()
        fig.savefig(p, dpi=110)
        plt.close(fig)
        return p


def _resolve(scenario: Any, noise_m: float | None, latency_frames: int | None):
    from pentabot.sim.scenario import Scenario, load_scenario

    scn = scenario if isinstance(scenario, Scenario) else load_scenario(str(scenario))
    over: dict[str, Any] = {}
    if noise_m is not None:
        over["camera__noise_m"] = float(noise_m)
    if latency_frames is not None:
        over["camera__latency_frames"] = int(latency_frames)
    return scn.with_overrides(**over) if over else scn


def reference(scenario, seed: int, switches: int, dwell_s: float, path_laps: float):
    """The run's reference: (mode, targets (T, D) per sample, switch sample indices, start position (D,))."""
    import numpy as np

    from pentabot.sim import targets

    period = scenario.control_period_s
    if scenario.episode.target_mode == "path":
        way = np.asarray(scenario.episode.path_waypoints_m, float)
        duration = path_laps * len(way) * scenario.episode.path_leg_s
        t = np.arange(int(round(duration / period)) + 1) * period
        return "path", targets.path_target_at(t, way, scenario.episode.path_leg_s), np.zeros(0, int), way[0]
    seq = targets.target_sequence(scenario, switches, seed=seed, margin=0.8)
    per = int(round(dwell_s / period))
    ref = np.repeat(seq, per, axis=0)
    return "switch", ref, np.arange(switches) * per, scenario.workspace_center_m.copy()


def run_bench(
    scenario: Any,
    controller: Any,
    seed: int = 0,
    switches: int = 20,
    dwell_s: float = 3.0,
    noise_m: float | None = None,
    latency_frames: int | None = None,
    band_frac: float = 0.05,
    hold_s: float = 0.5,
    path_laps: float = 2.0,
    gains_path: str | Path | None = None,
) -> BenchResult:
    """Run `controller` (a Controller, or 'pid' / 'model' / 'X.onnx') on `scenario` (a Scenario or a
    name) and score it. `noise_m` / `latency_frames` override the scenario's camera; a controller
    given by name is built for the overridden scenario. Same arguments, same trajectory.

    A policy-like controller may expose `remap` (bool: trained with action remapping) and
    `last_action` ((C,) its output before remapping): the observation's "previous action" is
    then built as the envs build it (OnnxPolicy has both; classical controllers need neither)."""
    import numpy as np

    from pentabot.errors import PentabotError
    from pentabot.sim.controller import ControlInput, initial_previous_action, previous_action
    from pentabot.sim.controllers.factory import make_controller
    from pentabot.sim.field import hold_currents
    from pentabot.sim.metrics import evaluate_run
    from pentabot.sim.observation import ObservationBuilder
    from pentabot.sim.physics import BallPhysics
    from pentabot.sim.sensor import CameraModel

    if switches < 1:
        raise PentabotError(f"--switches must be >= 1, got {switches}")
    if not dwell_s > 0:
        raise PentabotError(f"--dwell-s must be > 0, got {dwell_s}")
    scn = _resolve(scenario, noise_m, latency_frames)
    ctl = make_controller(controller, scn, gains_path) if isinstance(controller, str) else controller
    mode, ref, starts, start_pos = reference(scn, seed, switches, dwell_s, path_laps)
    n_steps, dim, n_coils, period = len(ref), scn.dim, scn.n_coils, scn.control_period_s

    # Separate seeded streams for the physics and the camera noise: same seed, same run.
    ss = np.random.SeedSequence(seed)
    phys_seed, cam_seed = (int(s.generate_state(1)[0]) for s in ss.spawn(2))
    phys = BallPhysics(scn, 1, seed=phys_seed)
    cam = CameraModel(scn, 1, seed=cam_seed)
    hold, _ = hold_currents(start_pos[None, :], scn)
    phys.reset(None, start_pos[None, :], None, hold)
    cam.reset(None, start_pos[None, :], 0.0)
    builder = ObservationBuilder(scn)
    builder.reset(1)
    ctl.reset()

    t_s = np.arange(n_steps) * period
    pos = np.zeros((n_steps, dim))
    meas = np.zeros((n_steps, dim))
    duty_log = np.zeros((n_steps, n_coils))
    cur_log = np.zeros((n_steps, n_coils))
    contact = np.zeros(n_steps, bool)
    prev_action = initial_previous_action(ctl, scn, start_pos, hold[0])[None, :]
    meas_now, vel_now = cam.pos_m, cam.estimator.vel
    t0 = time.perf_counter()
    for k in range(n_steps):
        pos[k] = phys.pos_m[0]
        meas[k] = meas_now[0]
        cur_log[k] = phys.current_a[0]
        target = ref[k]
        obs = builder.push(meas_now, vel_now, cam.frame_t_s, prev_action, target[None, :])
        inp = ControlInput(pos_m=meas_now[0].copy(), vel_m_s=vel_now[0].copy(), target_m=target.copy(),
                           t_s=float(t_s[k]), obs=obs[0])
        duty = np.asarray(ctl.act(inp), float).reshape(-1)
        if duty.shape != (n_coils,) or not np.all(np.isfinite(duty)):
            raise PentabotError(f"controller {ctl.name} returned duty {duty.tolist()} (need {n_coils} finite values): coils off")
        duty = np.clip(duty, -1.0, 1.0)
        duty_log[k] = duty
        # The observation's "previous action" is the policy's own output (before remapping).
        prev_action = previous_action(ctl, duty)[None, :]
        contact[k] = bool(phys.step(duty[None, :], period)[0])
        meas_now, vel_now, _ = cam.observe(phys.pos_m, t_s[k] + period)
    wall = time.perf_counter() - t0

    metrics = evaluate_run(t_s, pos, ref, scn.workspace_size_m, band_frac=band_frac, hold_s=hold_s,
                           starts=starts, initial_target_m=start_pos)
    return BenchResult(
        scenario=scn.name, controller=ctl.name, seed=seed, mode=mode, dwell_s=dwell_s,
        noise_m=float(scn.camera.noise_m), latency_frames=int(scn.camera.latency_frames),
        extent_m=np.asarray(scn.workspace_size_m, float).copy(), t_s=t_s, pos_m=pos, meas_m=meas, target_m=ref,
        duty=duty_log, current_a=cur_log, contact=contact, metrics=metrics, wall_s=wall,
    )


# ---------------------------------------------------------------- printing

def _fmt(x: float | None, spec: str) -> str:
    import math

    if x is None:
        return "-"
    return "n/a" if isinstance(x, float) and math.isnan(x) else format(x, spec)


def report(res: BenchResult) -> str:
    """The bench table: our figures beside the paper's."""
    m = res.metrics
    paper = PAPER.get(res.scenario, {"rel_error": None, "speed_mm_s": None})
    dim = len(m.rel_error)
    lines = [
        f"bench control: scenario {res.scenario}, controller {res.controller}, seed {res.seed}, "
        + (f"{m.n_switches} switches x {res.dwell_s:g} s dwell" if res.mode == "switch" else f"continuous path, {res.sim_s:.0f} s")
        + f", camera noise {res.noise_m * 1e3:.2f} mm, latency {res.latency_frames} frame(s)",
        f"  {'metric':<34}{'this run':>12}{'paper':>10}",
    ]
    for i in range(dim):
        ref = paper["rel_error"][i] if paper["rel_error"] and i < len(paper["rel_error"]) else None
        lines.append(f"  {'relative mean error ' + AXES[i]:<34}{_fmt(float(m.rel_error[i]), '.4f'):>12}{_fmt(ref, '.4g'):>10}")
    lines.append(f"  {'mean |error| (mm)':<34}{' / '.join(f'{e * 1e3:.2f}' for e in m.mean_abs_error_m):>12}{'-':>10}")
    if res.mode == "switch":
        lines += [
            f"  {'mean speed (mm/s)':<34}{_fmt(m.mean_speed_m_s * 1e3, '.1f'):>12}{_fmt(paper['speed_mm_s'], '.0f'):>10}",
            f"  {'median settling time, 5% band (s)':<34}{_fmt(m.median_settle_time_s, '.2f'):>12}{'-':>10}",
            f"  {'mean overshoot (% of step)':<34}{_fmt(m.mean_overshoot * 100, '.1f'):>12}{'-':>10}",
            f"  {'success (reached and held 0.5 s)':<34}{f'{sum(s.reached for s in m.switches)}/{m.n_switches}':>12}{'-':>10}",
        ]
    lines += [
        f"  {'time within the 5% band':<34}{_fmt(m.time_in_band * 100, '.1f') + '%':>12}{'-':>10}",
        f"  {'steps with wall contact':<34}{res.contact_steps:>12d}{'-':>10}",
    ]
    if res.wall_s > 0:  # a trace scored from a log has no wall time of its own
        lines.append(f"  simulated {res.sim_s:.1f} s in {res.wall_s:.2f} s wall ({res.sim_s / res.wall_s:.1f}x real time)")
    return "\n".join(lines)


def sweep_table(results: list[tuple[str, BenchResult]], what: str) -> str:
    """A table of a noise or latency sweep: one row per setting."""
    dim = len(results[0][1].metrics.rel_error)
    head = f"  {what:>14}" + "".join(f"{'rel err ' + AXES[i]:>12}" for i in range(dim))
    head += f"{'speed mm/s':>12}{'success':>9}{'in band':>9}{'contacts':>9}"
    lines = [head]
    for label, r in results:
        m = r.metrics
        row = f"  {label:>14}" + "".join(f"{m.rel_error[i]:>12.4f}" for i in range(dim))
        succ = "-" if r.mode == "path" else f"{sum(s.reached for s in m.switches)}/{m.n_switches}"
        row += f"{_fmt(m.mean_speed_m_s * 1e3, '.1f'):>12}{succ:>9}{m.time_in_band * 100:>8.1f}%{r.contact_steps:>9d}"
        lines.append(row)
    return "\n".join(lines)


# ---------------------------------------------------------------- CLI

def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of `pentabot bench control` (cheap: no heavy imports)."""
    p.add_argument("--scenario", default="2d", help="2d, 3d, transport or a scenario .toml (default 2d)")
    p.add_argument("--controller", default="model", help="pid, model or POLICY.onnx (default model)")
    p.add_argument("--seed", type=int, default=0, help="seed of the target sequence and the camera noise")
    p.add_argument("--switches", type=int, default=20, help="number of target switches (default 20)")
    p.add_argument("--dwell-s", type=float, default=3.0, help="time each target is held, s (default 3)")
    p.add_argument("--laps", type=float, default=2.0, help="laps of the continuous path (transport; default 2)")
    p.add_argument("--noise-mm", type=float, default=None, help="camera position noise, mm (default: the scenario's)")
    p.add_argument("--latency-frames", type=int, default=None, help="camera latency, frames (default: the scenario's)")
    p.add_argument("--sweep", choices=("noise", "latency"), default=None,
                   help=f"run a sweep: noise {list(NOISE_SWEEP_MM)} mm or latency {list(LATENCY_SWEEP_FRAMES)} frames")
    p.add_argument("--gains", default=None, help="gains file for pid/model (default sim/controllers/gains.toml)")
    p.add_argument("--out", default=None, help="output folder for the figure and CSV (default out/bench/SCENARIO_CONTROLLER)")
    p.add_argument("--no-figure", action="store_true", help="skip the trajectory figure")


def run(args: argparse.Namespace) -> int:
    """Run the bench (or a sweep), print the table(s), write the figure and CSV."""
    from pentabot.errors import UsageError

    if args.noise_mm is not None and not 0.0 <= args.noise_mm <= 10.0:
        raise UsageError(f"--noise-mm must be within [0, 10], got {args.noise_mm}")
    if args.latency_frames is not None and not 0 <= args.latency_frames <= 20:
        raise UsageError(f"--latency-frames must be within [0, 20], got {args.latency_frames}")
    if args.laps <= 0:
        raise UsageError(f"--laps must be > 0, got {args.laps}")
    label = Path(args.controller).stem if args.controller.endswith(".onnx") else args.controller
    out = Path(args.out) if args.out else Path("out") / "bench" / f"{Path(args.scenario).stem}_{label}"
    common = dict(seed=args.seed, switches=args.switches, dwell_s=args.dwell_s, path_laps=args.laps, gains_path=args.gains)
    noise_m = None if args.noise_mm is None else args.noise_mm * 1e-3

    if args.sweep:
        from tqdm import tqdm

        if args.sweep == "noise":
            points = [(f"{v:g} mm", dict(noise_m=v * 1e-3, latency_frames=args.latency_frames)) for v in NOISE_SWEEP_MM]
        else:
            points = [(f"{v} frame(s)", dict(noise_m=noise_m, latency_frames=v)) for v in LATENCY_SWEEP_FRAMES]
        results = []
        for lab, kw in tqdm(points, desc=f"{args.sweep} sweep", leave=False):
            results.append((lab, run_bench(args.scenario, args.controller, **common, **kw)))
        r0 = results[0][1]
        print(f"bench control sweep ({args.sweep}): scenario {r0.scenario}, controller {r0.controller}, seed {args.seed}")
        print(sweep_table(results, args.sweep))
        return 0

    res = run_bench(args.scenario, args.controller, noise_m=noise_m, latency_frames=args.latency_frames, **common)
    print(report(res))
    csv = res.to_csv(out / "run.csv")
    written = [str(csv)]
    if not args.no_figure:
        written.append(str(res.plot(out / "trajectory.png")))
    print("wrote " + ", ".join(written))
    return 0
