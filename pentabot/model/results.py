"""The result of one closed-loop run scored with the paper's metrics (pentabot.model.metrics):
its samples, figures, CSV, trajectory figure and the printed table beside the paper's numbers.
Shared by the simulator's bench, the host's scoring of a logged run, and training's evaluation."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

    from pentabot.model.metrics import RunMetrics

# The paper's figures (SPEC §6), printed beside ours; None where the paper gives no number.
PAPER = {
    "2d": {"rel_error": (0.05, 0.0608), "speed_mm_s": 62.0},
    "3d": {"rel_error": None, "speed_mm_s": 96.0},
    "transport": {"rel_error": None, "speed_mm_s": None},
}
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
    extent_m: np.ndarray  # (D,) workspace extent per axis
    t_s: np.ndarray  # (T,)
    pos_m: np.ndarray  # (T, D) true ball position
    meas_m: np.ndarray  # (T, D) camera measurement the controller saw
    target_m: np.ndarray  # (T, D)
    duty: np.ndarray  # (T, C) commanded duty
    current_a: np.ndarray  # (T, C) coil currents
    contact: np.ndarray  # (T,) bool: the ball touched a wall during the step
    metrics: RunMetrics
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
        from pentabot.extras import pyplot

        plt = pyplot("the trajectory figure")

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
        + (
            f"{m.n_switches} switches x {res.dwell_s:g} s dwell"
            if res.mode == "switch"
            else f"continuous path, {res.sim_s:.0f} s"
        )
        + f", camera noise {res.noise_m * 1e3:.2f} mm, latency {res.latency_frames} frame(s)",
        f"  {'metric':<34}{'this run':>12}{'paper':>10}",
    ]
    for i in range(dim):
        ref = paper["rel_error"][i] if paper["rel_error"] and i < len(paper["rel_error"]) else None
        lines.append(
            f"  {'relative mean error ' + AXES[i]:<34}{_fmt(float(m.rel_error[i]), '.4f'):>12}{_fmt(ref, '.4g'):>10}"
        )
    lines.append(f"  {'mean |error| (mm)':<34}{' / '.join(f'{e * 1e3:.2f}' for e in m.mean_abs_error_m):>12}{'-':>10}")
    if res.mode == "switch":
        lines += [
            f"  {'mean speed (mm/s)':<34}{_fmt(m.mean_speed_m_s * 1e3, '.1f'):>12}"
            f"{_fmt(paper['speed_mm_s'], '.0f'):>10}",
            f"  {'median settling time, 5% band (s)':<34}{_fmt(m.median_settle_time_s, '.2f'):>12}{'-':>10}",
            f"  {'mean overshoot (% of step)':<34}{_fmt(m.mean_overshoot * 100, '.1f'):>12}{'-':>10}",
            f"  {'success (reached and held 0.5 s)':<34}"
            f"{f'{sum(s.reached for s in m.switches)}/{m.n_switches}':>12}{'-':>10}",
        ]
    lines += [
        f"  {'time within the 5% band':<34}{_fmt(m.time_in_band * 100, '.1f') + '%':>12}{'-':>10}",
        f"  {'steps with wall contact':<34}{res.contact_steps:>12d}{'-':>10}",
    ]
    if res.wall_s > 0:  # a trace scored from a log has no wall time of its own
        lines.append(
            f"  simulated {res.sim_s:.1f} s in {res.wall_s:.2f} s wall ({res.sim_s / res.wall_s:.1f}x real time)"
        )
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


