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

from pathlib import Path

import numpy as np

from pentabot.model.controller import ControlInput
from pentabot.model.controllers import allocation
from pentabot.model.controllers.gains import Gains, load_gains
from pentabot.model.controllers.load_adapt import LoadAdapter
from pentabot.model.controllers.motion import MotionLaw


class PidController:
    """Per-axis PID with feed-forward; implements pentabot.model.controller.Controller."""

    name = "pid"

    def __init__(self, scenario, gains: Gains | None = None, gains_path: str | Path | None = None) -> None:
        self.scenario = scenario
        self.gains = g = gains if gains is not None else load_gains("pid", scenario, gains_path)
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
        self.law.reset()
        self.allocator.reset()

    def frame_accel_m_s2(self) -> np.ndarray | None:
        """The acceleration this controller commanded over the next frame's interval (the
        tracker's input, model.estimator.BallTracker), or None when off."""
        return self.law.frame_accel_m_s2()

    def act(self, inp: ControlInput) -> np.ndarray:
        g = self.gains
        pos, vel, accel = self.law.accel(inp.pos_m, inp.vel_m_s, inp.target_m)
        force = self.mass_kg * accel - self.load_n
        # `iterations` linearizations per period (1: the classical single linearized solve).
        currents = self.allocator.solve(pos, force, iterations=g["iterations"], tol_n=0.0)
        self.adapter.update(np.asarray(inp.target_m, float), np.asarray(inp.pos_m, float), vel)
        return self.adapter.apply(allocation.currents_to_duty(currents, self.scenario))
