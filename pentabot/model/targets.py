"""Target positions for episodes and benchmarks: random multi-target switching, fixed seeded
sequences, and the continuous transport path (cosine-eased legs through waypoints)."""

from __future__ import annotations

import numpy as np
from numpy.typing import DTypeLike

from pentabot.model.scenario import Scenario


def random_targets(scenario: Scenario, rng: np.random.Generator, n: int, margin: float | None = None) -> np.ndarray:
    """n targets, uniform in the inner `margin` fraction (per axis) of the workspace, (n, D) m."""
    m = scenario.episode.target_margin if margin is None else margin
    half = scenario.workspace_half_m * m
    return scenario.workspace_center_m + rng.uniform(-1.0, 1.0, size=(n, scenario.dim)) * half


def target_sequence(scenario: Scenario, n_targets: int, seed: int = 0, margin: float = 0.8,
                    min_step_frac: float = 0.25) -> np.ndarray:
    """A fixed, seeded sequence of targets (n_targets, D) for benchmarks; consecutive targets
    differ by at least `min_step_frac` of the workspace extent (so every switch is a move)."""
    rng = np.random.default_rng(seed)
    out = [random_targets(scenario, rng, 1, margin)[0]]
    extent = float(np.linalg.norm(scenario.workspace_size_m))
    while len(out) < n_targets:
        cand = random_targets(scenario, rng, 1, margin)[0]
        if np.linalg.norm(cand - out[-1]) >= min_step_frac * extent:
            out.append(cand)
    return np.array(out)


def sequence_target_at(t_s: np.ndarray | float, targets_m: np.ndarray, dwell_s: float) -> np.ndarray:
    """The target at time(s) t_s of a piecewise-constant sequence held `dwell_s` each (last one held)."""
    i = np.minimum((np.asarray(t_s) // dwell_s).astype(int), len(targets_m) - 1)
    return targets_m[i]


def path_target_at(t_s: np.ndarray | float, waypoints_m: np.ndarray, leg_s: float) -> np.ndarray:
    """Continuous reference on a closed path through `waypoints_m` (K, D): leg j goes from
    waypoint j to j+1 in `leg_s` with cosine easing (zero speed at waypoints). Shape (..., D)."""
    w = np.asarray(waypoints_m, dtype=float)
    t = np.asarray(t_s, dtype=float)
    phase = t / leg_s
    leg = np.floor(phase).astype(int) % len(w)
    frac = phase - np.floor(phase)
    ease = 0.5 - 0.5 * np.cos(np.pi * frac)
    a, b = w[leg], w[(leg + 1) % len(w)]
    return a + (b - a) * ease[..., None]


class TargetSchedule:
    """Per-env targets that follow the scenario's episode settings, vectorized over N envs.

    "random": a new uniform target after a dwell drawn from episode.target_dwell_s;
    "path": the continuous transport path (all envs start at waypoint 0 at t = 0).
    """

    def __init__(self, scenario: Scenario, n_envs: int, rng: np.random.Generator, dtype: DTypeLike = np.float64):
        self.scenario = scenario
        self.n_envs = n_envs
        self.rng = rng
        self.mode = scenario.episode.target_mode
        self.target_m = np.tile(scenario.workspace_center_m, (n_envs, 1)).astype(dtype)
        self.next_switch_s = np.zeros(n_envs)
        self._waypoints = np.asarray(scenario.episode.path_waypoints_m, dtype=float)

    def _dwell(self, n: int) -> np.ndarray:
        lo, hi = self.scenario.episode.target_dwell_s
        return self.rng.uniform(lo, hi, size=n)

    def reset(self, idx: np.ndarray | slice | None = None, t_s: float = 0.0) -> None:
        """New targets (and dwell clocks) for envs `idx` (all if None) at episode time t_s."""
        sel = np.arange(self.n_envs)[slice(None) if idx is None else idx]
        if self.mode == "path":
            self.target_m[sel] = path_target_at(
                np.full(len(sel), t_s), self._waypoints, self.scenario.episode.path_leg_s
            )
            return
        self.target_m[sel] = random_targets(self.scenario, self.rng, len(sel))
        self.next_switch_s[sel] = t_s + self._dwell(len(sel))

    def update(self, t_s: np.ndarray) -> np.ndarray:
        """Advance to episode times t_s (N,); returns the targets (N, D) (buffer reused)."""
        if self.mode == "path":
            self.target_m[...] = path_target_at(t_s, self._waypoints, self.scenario.episode.path_leg_s)
            return self.target_m
        due = t_s >= self.next_switch_s
        if due.any():
            idx = np.flatnonzero(due)
            self.target_m[idx] = random_targets(self.scenario, self.rng, len(idx))
            self.next_switch_s[idx] = t_s[idx] + self._dwell(len(idx))
        return self.target_m
