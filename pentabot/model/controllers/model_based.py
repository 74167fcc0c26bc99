"""Model-based baseline: a PD law gives the wanted force, the currents come from inverting the field model.

Per period: the measured position is extrapolated over the camera latency (p + v * latency),
a PID law with feed-forward gives F_w = m_eff (kp e + ki integral(e) - kd v) - (gravity +
buoyancy) - drag(v), and damped Gauss-Newton on the scenario's field model F(I) = F_w within
the current and polarity limits (allocation.py, OctoMag-style inversion) gives the currents;
duty = I R_i / V per coil. It assumes the scenario it is given (the nominal one, or an
identified rig.toml): field model and per-coil gains, weight, drag, R, camera latency; the
integrator (zone and cap in gains.toml) absorbs what that model gets wrong in the weight or
the gain, up to about 40 % of the weight.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pentabot.model.controller import ControlInput
from pentabot.model.controllers import allocation
from pentabot.model.controllers.gains import Gains, load_gains
from pentabot.model.controllers.integrator import ErrorIntegrator
from pentabot.model.controllers.load_adapt import LoadAdapter
from pentabot.model.controllers.predictor import LatencyPredictor


class ModelBasedController:
    """PD + field-model inversion; implements pentabot.model.controller.Controller."""

    name = "model"

    def __init__(self, scenario, gains: Gains | None = None, gains_path: str | Path | None = None) -> None:
        self.scenario = scenario
        self.gains = g = gains if gains is not None else load_gains("model", scenario, gains_path)
        self.mass_kg = scenario.effective_mass_kg
        self.load_n = allocation.static_load_n(scenario)
        self.allocator = allocation.Allocator(scenario, g["damping"], g["reg"], g["restart_tol_rel"])
        cam = scenario.camera
        self.latency_s = cam.latency_frames / cam.fps if g["predict_latency"] else 0.0
        self.predictor = LatencyPredictor(scenario.dim, scenario.control_period_s, self.latency_s, 1.0 / cam.fps)
        self._tracker_input = bool(g["tracker_input"])
        self.integrator = ErrorIntegrator(scenario.dim, g["integral_zone_m"], g["integral_limit_m_s"])
        self.adapter = LoadAdapter(g.load_adapt(), scenario.control_period_s)
        self.reset()

    def handover(self, pos_m: np.ndarray, current_a: np.ndarray) -> None:
        """Take over a ball held at `pos_m` by `current_a` (bumpless): the load gain starts at the
        ratio of those currents to the ones this controller's model holds the ball with there."""
        from pentabot.model.field import hold_currents

        model_a, _ = hold_currents(np.asarray(pos_m, float)[None, :], self.scenario)
        self.adapter.handover(model_a[0], current_a)

    def reset(self) -> None:
        self.adapter.reset()
        self.allocator.reset()
        self.integrator.reset()
        self.predictor.reset()
        self._vel_m_s: np.ndarray | None = None

    def frame_accel_m_s2(self) -> np.ndarray | None:
        """The acceleration this controller's model says acted on the ball over the next frame's
        interval (the tracker's input, model.estimator.BallTracker), or None when off."""
        return self.predictor.frame_accel_m_s2() if self._tracker_input else None

    def drag_n(self, vel_m_s: np.ndarray) -> np.ndarray:
        """Modelled fluid drag on the ball (and payload), N: linear plus quadratic, against v."""
        s = self.scenario
        speed = float(np.linalg.norm(vel_m_s))
        return -(s.linear_drag_n_s_m + s.quadratic_drag_n_s2_m2 * speed) * vel_m_s

    def act(self, inp: ControlInput) -> np.ndarray:
        g = self.gains
        vel = np.asarray(inp.vel_m_s, float)
        s = g["vel_filter"]
        vel = self._vel_m_s = vel if self._vel_m_s is None else s * self._vel_m_s + (1.0 - s) * vel
        pos, vel = self.predictor.predict(np.asarray(inp.pos_m, float), vel)
        # The prediction must not leave the box: the model is only trusted inside it.
        pos = np.clip(pos, self.scenario.workspace_lo_m, self.scenario.workspace_hi_m)
        err = np.asarray(inp.target_m, float) - pos
        integral = self.integrator.update(np.asarray(inp.target_m, float) - np.asarray(inp.pos_m, float),
                                          self.scenario.control_period_s)
        lim = g["accel_limit_m_s2"]
        known = np.clip(g.kp_1_s2 * err - g.kd_1_s * vel, -lim, lim)
        self.predictor.push(known)
        accel = np.clip(known + g.ki_1_s3 * integral, -lim, lim)
        force = self.mass_kg * accel - self.load_n
        if g["drag_feedforward"]:
            force = force - self.drag_n(vel)
        tol = g["tol_rel"] * self.allocator.force_scale_n
        currents = self.allocator.solve(pos, force, iterations=g["iterations"], tol_n=tol)
        self.adapter.update(np.asarray(inp.target_m, float), np.asarray(inp.pos_m, float), vel)
        return self.adapter.apply(allocation.currents_to_duty(currents, self.scenario))
