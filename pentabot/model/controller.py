"""The one controller interface that every controller implements (PID, model-based, ONNX
policy): it gets a ControlInput each control period and returns one duty per coil."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from pentabot.model.scenario import Scenario


@dataclass
class ControlInput:
    """What a controller sees each control period (estimates, as the host would have them)."""

    pos_m: np.ndarray  # (D,) estimated ball position
    vel_m_s: np.ndarray  # (D,) estimated velocity
    target_m: np.ndarray  # (D,) current target
    t_s: float
    obs: np.ndarray  # (obs_dim,) observation from ObservationBuilder (policies use it)


@runtime_checkable
class Controller(Protocol):
    """A controller: `act` returns (C,) duty in [-1, 1], already remapped if it uses remapping."""

    name: str

    def reset(self) -> None:
        """Forget internal state (integrators, filters) before a new run."""
        ...

    def act(self, inp: ControlInput) -> np.ndarray:
        """Duty per coil, (C,) in [-1, 1]."""
        ...


def previous_action(controller: Controller, duty: np.ndarray) -> np.ndarray:
    """What the observation's "previous action" is after a step: the controller's own output
    before remapping (`last_action`, which policies keep), else the duty it returned."""
    return np.asarray(getattr(controller, "last_action", duty), dtype=float).reshape(-1)


def handover_current_a(duty: np.ndarray, scenario: Scenario) -> np.ndarray:
    """The currents a controller built on `scenario` is told hold the ball when it takes over
    (its `handover`) from the duties driving the coils then: duty x the scenario's amps per duty.
    A host knows the duties, not the currents, so on a rig whose coil resistance differs from the
    scenario's these are the currents the controller's own rig would carry at those duties, and
    the load gain it starts from absorbs the resistance error too. The bench and the training envs
    hand over the same. (C,) from a flat duty (its first C entries), or (N, C) from (N, C)."""
    d = np.asarray(duty, float)
    d = d.reshape(-1)[: scenario.n_coils] if d.ndim <= 1 else d
    return d * np.asarray(scenario.amp_per_duty_each)


def initial_previous_action(controller: Controller, scenario: Scenario, pos_m: np.ndarray,
                            current_a: np.ndarray) -> np.ndarray:
    """The "previous action" before the first step, as the envs set it at reset: the duty that
    drives `current_a` (the hold currents at `pos_m`), divided by the remap weight for a
    policy trained with remapping, so a policy starts from what it was trained on. (C,)"""
    from pentabot.model.remap import remap_weight

    duty = np.clip(np.asarray(current_a, float).reshape(-1) / scenario.amp_per_duty_each, -1.0, 1.0)
    if getattr(controller, "remap", False):
        duty = np.clip(duty / remap_weight(np.asarray(pos_m, float).reshape(1, -1), scenario)[0], -1.0, 1.0)
    return duty
