"""The baselines' latency predictor (a Smith predictor for a double integrator).

The tracked position and velocity describe the ball when its frame was taken, `latency_s` ago
(the latency of the scenario the controller was given). The controller knows the accelerations
it commanded since: each held for one control period (zero-order hold). Integrating them over
the latency gives the state now,

    p_now = p_frame + v_frame L + sum_j a_j T (T / 2 + age_j),   v_now = v_frame + sum_j a_j T,

(age_j: time from the end of command j to now; with `extra_s` the last command is taken to go on
that much further: the duty's hold and the coil's lag) instead of p + v L, which ignores that the
controller itself is accelerating the ball. `known` is the part of the command the model trusts:
the PD part (an integrator or adapted load gain is a correction of what the model gets wrong,
not an acceleration of the ball). The same accelerations, one frame interval at a time,
are what `frame_accel_m_s2` hands the tracker (model.estimator.BallTracker)."""

from __future__ import annotations

import numpy as np


class LatencyPredictor:
    """The last commands (a ring of `steps` + 1 periods) and the prediction over the latency."""

    def __init__(self, dim: int, period_s: float, latency_s: float, frame_period_s: float,
                 extra_s: float = 0.0) -> None:
        self.period_s = float(period_s)
        self.latency_s = max(float(latency_s), 0.0)
        self.extra_s = max(float(extra_s), 0.0)  # beyond now: the last command assumed to go on
        self.steps = int(round(self.latency_s / self.period_s))
        self.frame_steps = max(1, int(round(frame_period_s / self.period_s)))
        self._hist = np.zeros((self.steps + self.frame_steps, dim))  # newest last
        # ZOH weights of each held command in p: a_j T (T/2 + age_j), oldest first
        ages = (np.arange(self.steps)[::-1]) * self.period_s
        self._wp = self.period_s * (0.5 * self.period_s + ages)
        self.reset()

    def reset(self) -> None:
        self._hist[:] = 0.0

    def push(self, accel_m_s2: np.ndarray) -> None:
        """Record the acceleration commanded this period (it acts until the next one)."""
        self._hist[:-1] = self._hist[1:]
        self._hist[-1] = accel_m_s2

    def predict(self, pos_m: np.ndarray, vel_m_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(pos, vel) now (plus extra_s) from the tracked state at the frame time, latency_s ago."""
        pos = np.asarray(pos_m, float) + np.asarray(vel_m_s, float) * self.latency_s
        vel = np.asarray(vel_m_s, float).copy()
        if self.steps:
            recent = self._hist[-self.steps:]
            pos = pos + self._wp @ recent
            vel = vel + self.period_s * recent.sum(axis=0)
        if self.extra_s:
            last, h = self._hist[-1], self.extra_s
            pos = pos + vel * h + 0.5 * last * h * h
            vel = vel + last * h
        return pos, vel

    def frame_accel_m_s2(self) -> np.ndarray:
        """The mean known acceleration over the frame interval that ends `latency_s` before the
        next control period (what the next frame's tracker update integrates over)."""
        n = self.steps
        span = self._hist[len(self._hist) - n - self.frame_steps: len(self._hist) - n]
        return span.mean(axis=0)
