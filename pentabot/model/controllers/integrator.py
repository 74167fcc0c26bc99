"""The baselines' error integrator: integral of e = target - position, only within a zone around
the target, capped per axis (anti-windup). It is what carries a rig whose gains differ from the
model (k, mass, payload, buoyancy): the cap must cover the bench's ranges (gains.toml)."""

from __future__ import annotations

import numpy as np


class ErrorIntegrator:
    """integral(e) per axis, m s; `update` returns it after one period."""

    def __init__(self, dim: int, zone_m: float, limit_m_s: float) -> None:
        self.zone_m, self.limit_m_s = float(zone_m), float(limit_m_s)
        self.value_m_s = np.zeros(dim)

    def reset(self) -> None:
        self.value_m_s[:] = 0.0

    def update(self, err_m: np.ndarray, dt_s: float) -> np.ndarray:
        near = np.abs(err_m) <= self.zone_m
        self.value_m_s = np.clip(self.value_m_s + np.where(near, err_m * dt_s, 0.0), -self.limit_m_s, self.limit_m_s)
        return self.value_m_s
