"""What the two classical baselines share: a motion law (motion.py) for the wanted acceleration,
a current allocator (allocation.py) for the force, and an adaptive load gain (load_adapt.py) on
the duty. pid.py and model_based.py differ only in how they solve for the currents."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pentabot.model.controllers import allocation
from pentabot.model.controllers.gains import Gains, load_gains
from pentabot.model.controllers.load_adapt import LoadAdapter
from pentabot.model.controllers.motion import MotionLaw


class LawBasedController:
    """The state and bookkeeping of a baseline whose gains are table `name` of gains.toml; a
    subclass gives `name` and `act` (pentabot.model.controller.Controller)."""

    name = "law"

    def __init__(self, scenario, gains: Gains | None = None, gains_path: str | Path | None = None) -> None:
        self.scenario = scenario
        self.gains = g = gains if gains is not None else load_gains(self.name, scenario, gains_path)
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
        """The acceleration this controller commanded over the next frame's interval (the
        tracker's input, model.estimator.BallTracker), or None when off."""
        return self.law.frame_accel_m_s2()

    def _duty(self, currents_a: np.ndarray, target_m: np.ndarray, pos_m: np.ndarray,
              vel_m_s: np.ndarray) -> np.ndarray:
        """The duty of `currents_a` under the adapted load gain, after updating it with this period's
        vertical error."""
        self.adapter.update(np.asarray(target_m, float), np.asarray(pos_m, float), vel_m_s)
        return self.adapter.apply(allocation.currents_to_duty(currents_a, self.scenario))
