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

import numpy as np

from pentabot.model.controller import ControlInput
from pentabot.model.controllers.law_based import LawBasedController


class ModelBasedController(LawBasedController):
    """PD + field-model inversion; implements pentabot.model.controller.Controller."""

    name = "model"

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
        return self._duty(currents, inp.target_m, inp.pos_m, vel)
