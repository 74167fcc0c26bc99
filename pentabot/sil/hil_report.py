"""The figures of a `pentabot hil` run, from what each part recorded on its own clock (all on
CLOCK_MONOTONIC): the host's telemetry log, the world's record, the board's applied-duty log.

Definitions (all after the first cycle, which also solves for the hold currents once):
  command interval   time between consecutive set_duties writes of the host (t_send);
  jitter             |interval - period|;
  cycle work         from the frame read to the command written (t_send - t_capture);
  deadline misses    control periods in which no command was sent: a gap of n periods
                     (rounded) between two commands misses n - 1 of them;
  overruns           cycles whose work took longer than the period;
  exposure -> PWM    from a frame's exposure (its stamp) to the moment the board applied the
                     duty the host computed from it (the board's own applied-duty log);
  link round trip    set_duties -> its answer, as the host's link measured it;
  held               the run ended by itself (done), and from 1 s after the coils took over the
                     true ball stayed within `hold_tolerance_m` (rms) and 3 x that (max) of the target.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pentabot.host.link import duties_to_counts
from pentabot.host.telemetry_log import read_log
from pentabot.sil.steal_monitor import steal_in

HOLD_TOLERANCE_M = 0.005
WARMUP_CYCLES = 1
SETTLE_S = 1.0


def _pct(v: np.ndarray, q: float) -> float:
    return float(np.percentile(v, q)) if v.size else float("nan")


@dataclass
class HilReport:
    """The figures of one run (times in ms unless named otherwise)."""

    period_ms: float
    fps: float
    duration_s: float
    cycles: int
    stop: str
    deadline_misses: int
    miss_fraction: float
    overruns: int
    interval_p50_ms: float
    interval_p99_ms: float
    interval_max_ms: float
    jitter_p50_ms: float
    jitter_p99_ms: float
    jitter_std_ms: float
    work_p50_ms: float
    work_p99_ms: float
    work_max_ms: float
    e2e_n: int
    e2e_p50_ms: float
    e2e_p99_ms: float
    e2e_max_ms: float
    rtt_p50_ms: float
    rtt_p99_ms: float
    rtt_max_ms: float
    rtt_count: int
    frames_exposed: int
    world_tick_late_p99_ms: float
    world_late_steps: int
    hold_rms_m: float
    hold_max_m: float
    held: bool
    notes: list[str] = field(default_factory=list)
    last_command_s: float = float("nan")   # CLOCK_MONOTONIC of the host's last command (where it stopped)
    world_budget_sleeps: int = 0           # sleeps of the world for its CPU budget (--realtime) ...
    world_budget_sleep_s: float = 0.0      # ... and their total length
    steal_ms: float = float("nan")         # time the hypervisor took from the machine's CPUs in the run (all CPUs)
    steal_per_cpu_ms: list[float] = field(default_factory=list)
    misses_in_steal: int = 0               # deadline misses whose gap saw steal (steal_monitor.steal_in)

    def lines(self) -> list[str]:
        r = self
        return [
            f"hil: period {r.period_ms:g} ms, camera {r.fps:g} fps, {r.duration_s:.1f} s, {r.cycles} cycles, "
            f"stop: {r.stop}",
            f"  deadline misses     {r.deadline_misses} ({100 * r.miss_fraction:.3f} % of periods), "
            f"overruns {r.overruns}",
            f"  command interval    p50 {r.interval_p50_ms:.3f}  p99 {r.interval_p99_ms:.3f}  "
            f"max {r.interval_max_ms:.3f} ms",
            f"  jitter |dt - T|     p50 {r.jitter_p50_ms:.3f}  p99 {r.jitter_p99_ms:.3f}  std {r.jitter_std_ms:.3f} ms",
            f"  cycle work          p50 {r.work_p50_ms:.3f}  p99 {r.work_p99_ms:.3f}  max {r.work_max_ms:.3f} ms",
            f"  exposure -> PWM     p50 {r.e2e_p50_ms:.3f}  p99 {r.e2e_p99_ms:.3f}  max {r.e2e_max_ms:.3f} ms "
            f"({r.e2e_n} commands matched in the board's duty log)",
            f"  link round trip     p50 {r.rtt_p50_ms:.3f}  p99 {r.rtt_p99_ms:.3f}  max {r.rtt_max_ms:.3f} ms "
            f"({r.rtt_count} round trips)",
            f"  world               {r.frames_exposed} frames, tick lateness p99 {r.world_tick_late_p99_ms:.3f} ms, "
            f"{r.world_late_steps} steps clamped, {r.world_budget_sleeps} sleeps for its CPU budget "
            f"({1e3 * r.world_budget_sleep_s:.1f} ms)",
            *([f"  machine steal       {r.steal_ms:.0f} ms taken by the hypervisor ("
               + ", ".join(f"cpu{i} {v:.0f}" for i, v in enumerate(r.steal_per_cpu_ms))
               + f" ms); {r.misses_in_steal} of {r.deadline_misses} misses had steal in their gap"]
              if np.isfinite(r.steal_ms) else []),
            f"  ball                {'held' if r.held else 'NOT held'}: rms {1e3 * r.hold_rms_m:.2f} mm, "
            f"max {1e3 * r.hold_max_m:.2f} mm from the target",
            *[f"  note: {n}" for n in r.notes],
        ]

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(asdict(self), indent=2) + "\n")


def _cycle_rows(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [r for r in rows if not r.get("event") and r.get("t_send") not in (None, "", "nan")]


def _floats(rows: list[dict[str, str]], key: str) -> np.ndarray:
    return np.array([float(r[key]) for r in rows])


def analyze(log_path: str | Path, record: dict[str, Any], duty_t_s: np.ndarray, duty_counts: np.ndarray,
            period_s: float, n_coils: int, pwm_top: int, hold_tolerance_m: float = HOLD_TOLERANCE_M,
            steal: tuple[np.ndarray, np.ndarray] | None = None) -> HilReport:
    """The figures of one run: the host log, the world's record (its .npz as a dict) and the
    board's applied-duty log (monotonic times (N,), signed counts (N, 5)); `steal`: the
    hypervisor's steal counters sampled beside the run (steal_monitor.StealMonitor.samples)."""
    _, rows = read_log(log_path)
    # the first cycle also solves for the hold currents at the first position (once, ~20 ms):
    # start-up, not the loop's timing
    cyc = _cycle_rows(rows)[WARMUP_CYCLES:]
    stop = next((r.get("detail", "") for r in rows if r.get("event") == "stop"), "no stop row")
    link = next((json.loads(r["detail"]) for r in rows if r.get("event") == "link_stats"), {})
    notes: list[str] = []
    n = len(cyc)
    t_send = _floats(cyc, "t_send") if n else np.zeros(0)
    t_cap = _floats(cyc, "t_capture") if n else np.zeros(0)
    t_exp = _floats(cyc, "t_s") if n else np.zeros(0)
    interval = np.diff(t_send)
    jitter = np.abs(interval - period_s)
    gaps = np.rint(interval / period_s).astype(int)
    misses = int(np.sum(np.maximum(gaps - 1, 0)))
    work = t_send - t_cap
    duration = float(t_send[-1] - t_send[0]) if n > 1 else 0.0
    expected = max(1, int(round(duration / period_s)))

    # exposure -> PWM: each new frame's command, found in the board's log of applied changes
    e2e = []
    j = candidates = 0
    last_exp = None
    for k, r in enumerate(cyc):
        if t_exp[k] == last_exp:
            continue   # the same frame as the cycle before: its command is not a new reaction
        last_exp = t_exp[k]
        counts, _ = duties_to_counts([float(r[f"duty_{i}"]) for i in range(5)], 5, pwm_top)
        while j < len(duty_t_s) and duty_t_s[j] < t_cap[k]:
            j += 1
        before = duty_counts[j - 1] if j > 0 else None
        if before is not None and tuple(before[:n_coils]) == counts[:n_coils]:
            continue   # no change to see
        candidates += 1
        i = j
        while i < len(duty_t_s) and duty_t_s[i] <= t_send[k] + 0.05:
            if tuple(duty_counts[i][:n_coils]) == counts[:n_coils]:
                e2e.append(duty_t_s[i] - t_exp[k])
                break
            i += 1
    e2e_a = np.array(e2e)
    if len(e2e_a) < 0.9 * candidates:
        notes.append(f"only {len(e2e_a)} of {candidates} changed commands were found in the board's duty log")

    # the ball: truth at exposures after the coils took over + SETTLE_S, against the target
    truth = np.asarray(record["truth_m"], float)
    t_truth = np.asarray(record["t_exposure_s"], float)
    released = float(record["released_at_s"])
    hold_rms = hold_max = float("nan")
    held = False
    if n and np.isfinite(released):
        dim = truth.shape[1]
        axes = "xyz"[:dim] if dim == 3 else "xy"
        target = np.array([[float(r[f"target_{a}_m"]) for a in axes] for r in cyc])
        sel = (t_truth >= released + SETTLE_S) & (t_truth <= t_send[-1])
        if sel.any():
            idx = np.clip(np.searchsorted(t_exp, t_truth[sel]), 0, n - 1)
            err = np.linalg.norm(truth[sel] - target[idx], axis=1)
            hold_rms, hold_max = float(np.sqrt(np.mean(err**2))), float(err.max())
            held = stop.startswith("done") and hold_rms < hold_tolerance_m and hold_max < 3 * hold_tolerance_m
        else:
            notes.append(f"the run was shorter than the {SETTLE_S:g} s settling time: holding not judged")
    elif not np.isfinite(released):
        notes.append("the firmware never drove a coil: the ball was never released")
    late = np.asarray(record["tick_late_s"], float)
    steal_ms, steal_cpu, in_steal = float("nan"), [], 0
    if steal is not None and steal[0].size >= 2:
        t_st, st = steal
        steal_cpu = [float(v) * 1e3 for v in st[-1] - st[0]]
        steal_ms = float(sum(steal_cpu))
        in_steal = int(sum(gaps[i] - 1 for i in np.flatnonzero(gaps > 1)
                           if steal_in(t_st, st, t_send[i], t_send[i + 1]) > 0))
    return HilReport(
        period_ms=period_s * 1e3, fps=1.0 / float(record["frame_period_s"]), duration_s=duration, cycles=n,
        stop=stop, deadline_misses=misses, miss_fraction=misses / expected, overruns=int(np.sum(work > period_s)),
        interval_p50_ms=_pct(interval, 50) * 1e3, interval_p99_ms=_pct(interval, 99) * 1e3,
        interval_max_ms=float(interval.max() * 1e3) if interval.size else float("nan"),
        jitter_p50_ms=_pct(jitter, 50) * 1e3, jitter_p99_ms=_pct(jitter, 99) * 1e3,
        jitter_std_ms=float(np.std(interval) * 1e3) if interval.size else float("nan"),
        work_p50_ms=_pct(work, 50) * 1e3, work_p99_ms=_pct(work, 99) * 1e3,
        work_max_ms=float(work.max() * 1e3) if work.size else float("nan"),
        e2e_n=len(e2e_a), e2e_p50_ms=_pct(e2e_a, 50) * 1e3, e2e_p99_ms=_pct(e2e_a, 99) * 1e3,
        e2e_max_ms=float(e2e_a.max() * 1e3) if e2e_a.size else float("nan"),
        rtt_p50_ms=float(link.get("rtt_p50_ms", float("nan"))), rtt_p99_ms=float(link.get("rtt_p99_ms", float("nan"))),
        rtt_max_ms=float(link.get("rtt_max_ms", float("nan"))), rtt_count=int(link.get("rtt_count", 0)),
        frames_exposed=int(len(t_truth)), world_tick_late_p99_ms=_pct(late, 99) * 1e3,
        world_late_steps=int(record["late_steps"]), hold_rms_m=hold_rms, hold_max_m=hold_max, held=held, notes=notes,
        last_command_s=float(t_send[-1]) if n else float("nan"),
        world_budget_sleeps=int(record.get("budget_sleeps", 0)),
        world_budget_sleep_s=float(record.get("budget_sleep_s", 0.0)),
        steal_ms=steal_ms, steal_per_cpu_ms=steal_cpu, misses_in_steal=in_steal,
    )
