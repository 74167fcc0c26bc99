"""The motion law both baselines share: from the tracked state to a wanted acceleration.

Per period: the tracked position and velocity (the frame's, `latency` old) are predicted to now
with the accelerations commanded since (predictor.LatencyPredictor, a Smith predictor); the
reference shaper (reference.ReferenceShaper) moves a smooth, acceleration-limited reference
towards the target; the law is

    a = a_ref + kp (r - p) + kd (v_ref - v) + ki integral(r - p),

clipped to accel_limit_m_s2 per axis. a_ref + kp (r - p) + kd (v_ref - v) is the part the model
trusts (what it expects the ball to do): it is what the predictor integrates and what the tracker
is handed per frame; the integral is a correction of what the model gets wrong (weight, gain).
What each baseline then does with the acceleration (one linearized allocation, or Gauss-Newton on
the field model with drag feed-forward) is its own business (pid.py, model_based.py).
"""

from __future__ import annotations

import numpy as np

from pentabot.model.controllers.gains import Gains
from pentabot.model.controllers.integrator import ErrorIntegrator
from pentabot.model.controllers.predictor import LatencyPredictor
from pentabot.model.controllers.reference import make_shaper


class MotionLaw:
    """Predictor, shaper, integrator and the PD + feed-forward law of one controller."""

    def __init__(self, gains: Gains, scenario) -> None:
        g = self.gains = gains
        cam = scenario.camera
        self.scenario = scenario
        predict = bool(g["predict_latency"])
        self.latency_s = cam.latency_frames / cam.fps if predict else 0.0
        self.predictor = LatencyPredictor(scenario.dim, scenario.control_period_s, self.latency_s, 1.0 / cam.fps,
                                          g["predict_extra_s"] if predict else 0.0)
        self.tracker_input = bool(g["tracker_input"])
        self.shaper = make_shaper(g, scenario)
        self.integrator = ErrorIntegrator(scenario.dim, g["integral_zone_m"], g["integral_limit_m_s"])
        self._vel_m_s: np.ndarray | None = None
        self.ref_vel_m_s = np.zeros(scenario.dim)  # the reference's velocity this period (feed-forward)

    def reset(self) -> None:
        self.predictor.reset()
        self.shaper.reset()
        self.integrator.reset()
        self._vel_m_s = None

    def frame_accel_m_s2(self) -> np.ndarray | None:
        """The acceleration the model says acted over the next frame's interval (the tracker's
        input, model.estimator.BallTracker), or None when tracker_input is off."""
        return self.predictor.frame_accel_m_s2() if self.tracker_input else None

    def accel(self, pos_m: np.ndarray, vel_m_s: np.ndarray, target_m: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(pos now, vel now, wanted acceleration) from the tracked state and the target, (D,) each."""
        g = self.gains
        vel = np.asarray(vel_m_s, float)
        s = g["vel_filter"]
        vel = self._vel_m_s = vel if self._vel_m_s is None else s * self._vel_m_s + (1.0 - s) * vel
        pos, vel = self.predictor.predict(np.asarray(pos_m, float), vel)
        # The prediction must not leave the box: the model is only trusted inside it.
        pos = np.clip(pos, self.scenario.workspace_lo_m, self.scenario.workspace_hi_m)
        ref, ref_vel, ref_accel = self.shaper.step(np.asarray(target_m, float), pos)
        self.ref_vel_m_s = ref_vel
        err = ref - pos
        integral = self.integrator.update(err, self.scenario.control_period_s)
        lim = g["accel_limit_m_s2"]
        known = np.clip(ref_accel + g.kp_1_s2 * err + g.kd_1_s * (ref_vel - vel), -lim, lim)
        self.predictor.push(known)
        return pos, vel, np.clip(known + g.ki_1_s3 * integral, -lim, lim)
