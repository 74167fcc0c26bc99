"""Model-based baseline: a PD law gives the wanted force, the currents come from inverting the field model.

Per period: the motion law (motion.py: the tracked state predicted over the camera latency with
the commanded accelerations, a shaped reference with its acceleration as feed-forward, PD plus
integral) gives an acceleration a, F_w = m_eff a - (gravity + buoyancy) - drag(v_ref), and damped
Gauss-Newton on the scenario's field model F(I) = F_w within the current and polarity limits
(allocation.py, OctoMag-style inversion) gives the currents; duty = I R_i / V per coil.
It assumes the scenario it is given (the nominal one, or an identified rig.toml): field
model and per-coil gains, weight, drag, R, camera latency and noise (the tracker's start); the
integrator and the adapted load gain (gains.toml) absorb what that
model gets wrong in the weight or the gain.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pentabot.model.controller import ControlInput
from pentabot.model.controllers import allocation
from pentabot.model.controllers.gains import Gains, load_gains
from pentabot.model.controllers.load_adapt import LoadAdapter
from pentabot.model.controllers.motion import MotionLaw


class ModelBasedController:
    """PD + field-model inversion; implements pentabot.model.controller.Controller."""

    name = "model"

    def __init__(self, scenario, gains: Gains | None = None, gains_path: str | Path | None = None) -> None:
        self.scenario = scenario
        self.gains = g = gains if gains is not None else load_gains("model", scenario, gains_path)
        self.mass_kg = scenario.effective_mass_kg
        self.load_n = allocation.static_load_n(scenario)
        self.allocator = allocation.Allocator(scenario, g["damping"], g["reg"], g["restart_tol_rel"])
        self.law = MotionLaw(g, scenario)
        self.adapter = LoadAdapter(g.load_adapt(), scenario.control_period_s)
        self.reset()

    def handover(self, pos_m: np.ndarray, current_a: np.ndarray) -> None:
        """Take over a ball held at `pos_m` by `current_a` (bumpless): the load gain starts at what
        those currents say about the rig (allocation.handover_scale)."""
        allocation.handover_scale(self.adapter, pos_m, current_a, self.scenario)

    def reset(self) -> None:
        self.adapter.reset()
        self.allocator.reset()
        self.law.reset()

    def frame_accel_m_s2(self) -> np.ndarray | None:
        """The acceleration this controller's model says acted on the ball over the next frame's
        interval (the tracker's input, model.estimator.BallTracker), or None when off."""
        return self.law.frame_accel_m_s2()

    def drag_n(self, vel_m_s: np.ndarray) -> np.ndarray:
        """Modelled fluid drag on the ball (and payload), N: linear plus quadratic, against v."""
        s = self.scenario
        speed = float(np.linalg.norm(vel_m_s))
        return -(s.linear_drag_n_s_m + s.quadratic_drag_n_s2_m2 * speed) * vel_m_s

    def act(self, inp: ControlInput) -> np.ndarray:
        g = self.gains
        pos, vel, accel = self.law.accel(inp.pos_m, inp.vel_m_s, inp.target_m)
        force = self.mass_kg * accel - self.load_n
        if g["drag_feedforward"]:
            # the drag of the reference's motion, not of the measured one: feed-forward only, so the
            # plant keeps its own damping in the loop (cancelling it costs phase margin under latency)
            force = force - self.drag_n(self.law.ref_vel_m_s)
        tol = g["tol_rel"] * self.allocator.force_scale_n
        currents = self.allocator.solve(pos, force, iterations=g["iterations"], tol_n=tol)
        self.adapter.update(np.asarray(inp.target_m, float), np.asarray(inp.pos_m, float), vel)
        return self.adapter.apply(allocation.currents_to_duty(currents, self.scenario))
