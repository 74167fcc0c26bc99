"""The baselines' reference shaper: a smooth, acceleration-limited path from where the ball is to
its target, with the path's acceleration as feed-forward (a two-degree-of-freedom loop).

A step of the target would ask a PD law for its whole error at once: the current saturates, the
ball overshoots, and the gains that settle fast also amplify camera noise. The shaper instead
moves a reference r towards the target per axis with a square-root law (the speed that can still
stop in the distance left, with the braking acceleration available in that direction, linear
near the target; a target moving along a path has its own velocity added) and a velocity loop
whose output is limited to what the rig can give:
`accel_m_s2` sideways and down, `up_accel_m_s2` up against gravity (the lift margin left
above the hold current, small on a weak rig). The controller then asks for
a = a_ref + kp (r - p) + kd (v_ref - v) (+ integral), so the feedback only corrects what the
model gets wrong, and its gains can be low (phase margin) while the transits stay fast.
"""

from __future__ import annotations

import numpy as np


JUMP_M = 1e-3  # a target that moves less than this per period is a path followed, not a switch


class ReferenceShaper:
    """Reference position, velocity and acceleration per axis (gravity along -last axis)."""

    def __init__(self, dim: int, period_s: float, accel_m_s2: float, up_accel_m_s2: float, gain_1_s: float) -> None:
        self.enabled = gain_1_s > 0  # off: the reference is the target itself (steps)
        self.period_s = float(period_s)
        self.gain_1_s = float(gain_1_s)  # the velocity loop's gain; the position gain is a quarter (critical)
        self.pos_gain_1_s = self.gain_1_s / 4.0
        self.a_pos = np.full(dim, float(accel_m_s2))  # largest + acceleration per axis
        self.a_neg = np.full(dim, float(accel_m_s2))  # largest - acceleration per axis
        self.a_pos[-1] = float(up_accel_m_s2)
        self.pos_m: np.ndarray | None = None
        self._last_target: np.ndarray | None = None
        self.vel_m_s = np.zeros(dim)
        self.accel_m_s2 = np.zeros(dim)

    def reset(self, pos_m: np.ndarray | None = None, vel_m_s: np.ndarray | None = None) -> None:
        """Start at `pos_m` with `vel_m_s` (None: at the first `step`'s position, at rest)."""
        self.pos_m = None if pos_m is None else np.asarray(pos_m, float).copy()
        self._last_target = None
        self.vel_m_s = np.zeros_like(self.vel_m_s) if vel_m_s is None else np.asarray(vel_m_s, float).copy()
        self.accel_m_s2[:] = 0.0

    def step(self, target_m: np.ndarray, start_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance one period towards `target_m`; the first call starts at `start_m`. Returns
        (r, v_ref, a_ref), the reference at the start of this period and its acceleration over it."""
        if not self.enabled:
            return np.asarray(target_m, float), np.zeros_like(self.vel_m_s), np.zeros_like(self.vel_m_s)
        if self.pos_m is None:
            self.pos_m = np.asarray(start_m, float).copy()
        target = np.asarray(target_m, float)
        # a target that moves on (a path) rather than jumps (a switch): its velocity is fed forward
        moved = np.zeros_like(target) if self._last_target is None else target - self._last_target
        target_vel = np.where(np.abs(moved) <= JUMP_M, moved / self.period_s, 0.0)
        self._last_target = target.copy()
        err = target - self.pos_m
        dist = np.abs(err)
        # braking towards the target uses the acceleration against the direction of travel
        brake = np.where(err > 0, self.a_neg, self.a_pos)
        k = self.pos_gain_1_s
        linear = brake / (k * k)
        speed = np.where(dist > linear, np.sqrt(2.0 * brake * np.maximum(dist - 0.5 * linear, 0.0)), k * dist)
        want_v = target_vel + np.sign(err) * speed
        accel = np.clip(self.gain_1_s * (want_v - self.vel_m_s), -self.a_neg, self.a_pos)
        r, v = self.pos_m.copy(), self.vel_m_s.copy()
        t = self.period_s
        self.pos_m = self.pos_m + self.vel_m_s * t + 0.5 * accel * t * t
        self.vel_m_s = self.vel_m_s + accel * t
        self.accel_m_s2 = accel
        return r, v, accel


def make_shaper(gains, scenario) -> ReferenceShaper:
    """The shaper of a baseline's gains (ref_* keys); ref_gain_1_s = 0 gives the plain target steps
    (a huge gain and acceleration: the reference jumps to the target in one period)."""
    return ReferenceShaper(scenario.dim, scenario.control_period_s, gains["ref_accel_m_s2"],
                           gains["ref_up_accel_m_s2"], gains["ref_gain_1_s"])
