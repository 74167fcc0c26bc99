"""PID baseline: per-axis PID on position with gravity/buoyancy feed-forward and current allocation.

F_w = m_eff a - (gravity + buoyancy), a from the motion law (motion.py: the tracked state
predicted over the camera latency, a shaped reference towards the target with its acceleration
as feed-forward, PD plus an integral that runs within `integral_zone_m` of the reference and is
capped, anti-windup). It assumes the scenario's weight, field model (for the allocation),
R and camera latency; no drag.
The currents that produce F_w come from one linearized, polarity-constrained least squares
about the previous period's currents (`iterations` Gauss-Newton steps of allocation.py, restarted from
the candidate starts only when it leaves a large force residual), and duty = I R / V.
"""

from __future__ import annotations

import numpy as np

from pentabot.model.controller import ControlInput
from pentabot.model.controllers.law_based import LawBasedController


class PidController(LawBasedController):
    """Per-axis PID with feed-forward; implements pentabot.model.controller.Controller."""

    name = "pid"

    def act(self, inp: ControlInput) -> np.ndarray:
        g = self.gains
        pos, vel, accel = self.law.accel(inp.pos_m, inp.vel_m_s, inp.target_m)
        force = self.mass_kg * accel - self.load_n
        # `iterations` linearizations per period (1: the classical single linearized solve).
        currents = self.allocator.solve(pos, force, iterations=g["iterations"], tol_n=0.0)
        return self._duty(currents, inp.target_m, inp.pos_m, vel)
