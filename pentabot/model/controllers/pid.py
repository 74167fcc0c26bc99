"""PID baseline: per-axis PID on position with gravity/buoyancy feed-forward and current allocation.

F_w = m_eff (kp e + ki integral(e) - kd v) - (gravity + buoyancy), e = target - position, v the
estimated velocity (derivative on the measurement: no kick when the target switches); the
integrator runs only within `integral_zone_m` of the target and is capped (anti-windup).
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
from pentabot.model.controllers.integrator import ErrorIntegrator
from pentabot.model.controllers.load_adapt import LoadAdapter


class PidController:
    """Per-axis PID with feed-forward; implements pentabot.model.controller.Controller."""

    name = "pid"

    def __init__(self, scenario, gains: Gains | None = None, gains_path: str | Path | None = None) -> None:
        self.scenario = scenario
        self.gains = g = gains if gains is not None else load_gains("pid", scenario, gains_path)
        self.mass_kg = scenario.effective_mass_kg
        self.load_n = allocation.static_load_n(scenario)
        self.allocator = allocation.Allocator(scenario, g["damping"], g["reg"], g["restart_tol_rel"])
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
        self.integrator.reset()
        self.allocator.reset()
        self._vel_m_s: np.ndarray | None = None
        self._last_t_s: float | None = None

    def _filter_velocity(self, vel_m_s: np.ndarray) -> np.ndarray:
        """The derivative filter: an EMA of the estimated velocity (noise of a finite difference)."""
        vel = np.asarray(vel_m_s, float)
        s = self.gains["vel_filter"]
        filtered = vel if self._vel_m_s is None else s * self._vel_m_s + (1.0 - s) * vel
        self._vel_m_s = filtered
        return filtered

    def act(self, inp: ControlInput) -> np.ndarray:
        g = self.gains
        pos = np.asarray(inp.pos_m, float)
        err = np.asarray(inp.target_m, float) - pos
        dt = self.scenario.control_period_s if self._last_t_s is None else max(inp.t_s - self._last_t_s, 0.0)
        self._last_t_s = inp.t_s
        integral = self.integrator.update(err, dt)
        vel = self._filter_velocity(inp.vel_m_s)
        accel = g.kp_1_s2 * err + g.ki_1_s3 * integral - g.kd_1_s * vel
        accel = np.clip(accel, -g["accel_limit_m_s2"], g["accel_limit_m_s2"])
        force = self.mass_kg * accel - self.load_n
        # `iterations` linearizations per period (1: the classical single linearized solve).
        currents = self.allocator.solve(pos, force, iterations=g["iterations"], tol_n=0.0)
        self.adapter.update(np.asarray(inp.target_m, float), np.asarray(inp.pos_m, float), vel)
        return self.adapter.apply(allocation.currents_to_duty(currents, self.scenario))
