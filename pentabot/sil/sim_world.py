"""The simulated rig of the software-closed loop: the simulator's ball and coils, driven by the
duties the firmware (emulator or simavr) actually applied, seen by the simulated camera.

On a real rig the world advances by itself; here `advance(period_s)` steps the physics by one
control period in lock step with the host loop, which lets the loop run at any period (1 ms
included) as fast as the machine allows.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from pentabot.model.field import hold_currents
from pentabot.sim.physics import BallPhysics
from pentabot.model.scenario import Scenario

DutySource = Callable[[], np.ndarray]  # -> (5,) duties in [-1, 1] as the firmware applied them


def reported_duties(link: object) -> DutySource:
    """A DutySource reading what the board last reported it applied (its duties_ack or telemetry); zero
    before the first report. For boards without a side channel (simavr, a pty from
    `pentabot emulate`)."""

    def applied() -> np.ndarray:
        sample = link.latest_applied()  # type: ignore[attr-defined]
        return sample.applied_duty if sample is not None else np.zeros(5)

    return applied


class SimWorld:
    """One simulated rig whose coils follow the firmware's applied duties."""

    def __init__(self, scenario: Scenario, applied_duties: DutySource, start_pos_m: np.ndarray | None = None,
                 seed: int = 0) -> None:
        self.scenario = scenario
        self.applied_duties = applied_duties
        self.physics = BallPhysics(scenario, 1, seed=seed)
        self.t_s = 0.0
        start = scenario.workspace_center_m if start_pos_m is None else np.asarray(start_pos_m, float)
        # The ball starts held at rest, as after a hand-off from a support: the coils carry the
        # hold currents (the first commands then take over).
        hold, _ = hold_currents(start[None, :], scenario)
        self.physics.reset(None, start[None, :], None, hold)
        # the duties that drive those currents: what the host hands its controller (LoopConfig.handover_duty)
        self.hold_duty = tuple((hold[0] / scenario.amp_per_duty_each).tolist())
        self.last_duty = np.zeros(scenario.n_coils)
        self.contacts = 0

    @property
    def true_pos_m(self) -> np.ndarray:
        """The ball's true position (D,), m."""
        return self.physics.pos_m[0].copy()

    def camera_state(self) -> tuple[np.ndarray, float]:
        """(true position, sim time): the simulated camera's view of the world."""
        return self.true_pos_m, self.t_s

    def advance(self, period_s: float) -> None:
        """Step the ball by one period with the coils at the firmware's applied duties."""
        duty5 = np.asarray(self.applied_duties(), dtype=float)
        self.last_duty = duty5[: self.scenario.n_coils]
        contact = self.physics.step(self.last_duty[None, :], period_s)
        self.contacts += int(bool(np.asarray(contact).reshape(-1)[0]))
        self.t_s += period_s
