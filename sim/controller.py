"""The one controller interface that every controller implements (PID, model-based, ONNX
policy): it gets a ControlInput each control period and returns one duty per coil."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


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
