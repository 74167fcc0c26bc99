"""Tracking metrics of a closed-loop run: relative error per axis, speed, settling, overshoot, success.

Definitions (SPEC §6, stated once here so the bench, training's evaluation and the report agree):

- relative mean error per axis = mean over the whole run of |p - target| on that axis, divided
  by the workspace extent on that axis (the paper's "absolute error divided by the
  controllable range").
- a target switch k has a segment [start_k, end_k) of samples with the same target. The ball
  has *settled* at the first sample from which every axis error stays within `band_frac` of
  that axis' extent (5% by default) until the end of the segment; settling time is measured
  from the switch. The target is *reached and held* (a success) when it settled and stayed
  settled for at least `hold_s` before the segment ended.
- speed of a switch = distance between the previous and the new target / settling time
  (the paper's 62 mm/s, 96 mm/s); mean speed is over the reached switches.
- overshoot of a switch = how far the ball went past the new target along the direction of
  the step (previous target -> new target), as a fraction of the step distance.
- for a continuous reference (transport) there are no switches: `time_in_band` (the fraction of
  samples with every axis inside the band) is the figure of merit beside the error.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class SwitchMetrics:
    """Metrics of one target switch (one dwell segment)."""

    start: int  # sample index of the switch
    end: int  # one past the last sample of the segment
    distance_m: float  # |new target - previous target|
    reached: bool  # settled and held for hold_s before the segment ended
    settle_time_s: float  # NaN when not reached
    speed_m_s: float  # distance / settle time; NaN when not reached
    overshoot: float  # fraction of the step distance; NaN for a zero-length step


@dataclass
class RunMetrics:
    """Summary of one run; arrays are per axis."""

    rel_error: np.ndarray  # (D,) mean |e| / extent
    mean_abs_error_m: np.ndarray  # (D,)
    max_abs_error_m: np.ndarray  # (D,) over the whole run
    time_in_band: float  # fraction of samples with every axis inside the band
    switches: list[SwitchMetrics] = field(default_factory=list)

    @property
    def n_switches(self) -> int:
        return len(self.switches)

    @property
    def success_rate(self) -> float:
        """Fraction of switches reached and held; NaN when there were none (continuous path)."""
        if not self.switches:
            return float("nan")
        return float(np.mean([s.reached for s in self.switches]))

    @property
    def mean_speed_m_s(self) -> float:
        return _nanmean([s.speed_m_s for s in self.switches])

    @property
    def median_settle_time_s(self) -> float:
        vals = [s.settle_time_s for s in self.switches if s.reached]
        return float(np.median(vals)) if vals else float("nan")

    @property
    def mean_overshoot(self) -> float:
        return _nanmean([s.overshoot for s in self.switches])


def _nanmean(values: list[float]) -> float:
    arr = np.asarray(values, dtype=float)
    arr = arr[np.isfinite(arr)]
    return float(arr.mean()) if arr.size else float("nan")


def relative_mean_error(pos_m: np.ndarray, target_m: np.ndarray, extent_m: np.ndarray) -> np.ndarray:
    """Mean |pos - target| per axis over all samples, divided by the extent of each axis: (D,)."""
    err = np.abs(np.asarray(pos_m, float) - np.asarray(target_m, float))
    return err.mean(axis=0) / np.asarray(extent_m, float)


def segment_starts(target_m: np.ndarray) -> np.ndarray:
    """Sample indices where the target changes (the first sample always starts a segment)."""
    tgt = np.asarray(target_m, float)
    changed = np.any(tgt[1:] != tgt[:-1], axis=1)
    return np.concatenate([[0], np.nonzero(changed)[0] + 1])


def settle_index(err_m: np.ndarray, band_m: np.ndarray) -> int | None:
    """First index from which every axis of `err_m` (n, D) stays within `band_m` to the end, or None."""
    inside = np.all(np.abs(err_m) <= band_m, axis=1)
    if inside.size == 0 or not inside[-1]:
        return None
    outside = np.nonzero(~inside)[0]
    return int(outside[-1] + 1) if outside.size else 0


def overshoot_fraction(pos_m: np.ndarray, prev_target_m: np.ndarray, target_m: np.ndarray) -> float:
    """Largest excursion past `target_m` along the step direction, as a fraction of the step."""
    step = np.asarray(target_m, float) - np.asarray(prev_target_m, float)
    dist = float(np.linalg.norm(step))
    if dist < 1e-9:
        return float("nan")
    beyond = (np.asarray(pos_m, float) - target_m) @ (step / dist)
    return max(0.0, float(beyond.max())) / dist


def evaluate_run(
    t_s: np.ndarray,
    pos_m: np.ndarray,
    target_m: np.ndarray,
    extent_m: np.ndarray,
    band_frac: float = 0.05,
    hold_s: float = 0.5,
    starts: np.ndarray | None = None,
    initial_target_m: np.ndarray | None = None,
) -> RunMetrics:
    """Compute RunMetrics of a run sampled at times `t_s` (T,) with positions and targets (T, D).

    `starts` are the switch sample indices (default: where the target changes); pass an empty
    array for a continuous reference. The first segment's step starts from `initial_target_m`
    (default: the ball's first position).
    """
    t = np.asarray(t_s, float)
    pos = np.asarray(pos_m, float)
    tgt = np.asarray(target_m, float)
    extent = np.asarray(extent_m, float)
    band = band_frac * extent
    err = pos - tgt
    abs_err = np.abs(err)
    if starts is None:
        starts = segment_starts(tgt)
    starts = np.asarray(starts, dtype=int)
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    hold_n = int(round(hold_s / dt)) if dt > 0 else 0

    switches: list[SwitchMetrics] = []
    prev = pos[0] if initial_target_m is None else np.asarray(initial_target_m, float)
    bounds = list(starts) + [len(t)]
    for k in range(len(starts)):
        a, b = bounds[k], bounds[k + 1]
        if b <= a:
            continue
        new = tgt[a]
        dist = float(np.linalg.norm(new - prev))
        idx = settle_index(err[a:b], band)
        reached = idx is not None and (b - a - idx) >= max(hold_n, 1)
        settle = float(t[a + idx] - t[a]) if reached else float("nan")
        # A zero settling time (already inside the band) has no meaningful speed.
        speed = dist / settle if reached and settle > 0 else float("nan")
        switches.append(
            SwitchMetrics(
                start=a,
                end=b,
                distance_m=dist,
                reached=bool(reached),
                settle_time_s=settle,
                speed_m_s=speed,
                overshoot=overshoot_fraction(pos[a:b], prev, new),
            )
        )
        prev = new

    return RunMetrics(
        rel_error=abs_err.mean(axis=0) / extent,
        mean_abs_error_m=abs_err.mean(axis=0),
        max_abs_error_m=abs_err.max(axis=0),
        time_in_band=float(np.mean(np.all(abs_err <= band, axis=1))),
        switches=switches,
    )
