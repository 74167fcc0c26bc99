"""Action remapping (SPEC §5, the paper's fix for the 1/d^3 nonlinearity): the commanded
duty of coil i is the action times w_i = min(d_m,i^2, 1), with d_m,i = |ball - coil_i| / ref_i
and ref_i the distance from coil i to the workspace centre (or scenario.remap.reference_distance_m).
So w = 1 at the workspace centre and farther, and falls as the ball nears a coil, where the
force per ampere grows fastest. Used by the envs and by the host, from the estimated position."""

from __future__ import annotations

import numpy as np

from pentabot.model.scenario import Scenario


def remap_weight(pos_m: np.ndarray, scenario: Scenario) -> np.ndarray:
    """w = min(d_m^2, 1) per coil, shape (N, C), for ball positions (N, D) in m."""
    pos = np.atleast_2d(np.asarray(pos_m))
    dtype = np.float32 if pos.dtype == np.float32 else np.float64
    inv_ref2 = 1.0 / scenario.remap_reference_m**2
    out = np.zeros((pos.shape[0], scenario.n_coils), dtype=dtype)
    tmp = np.empty(pos.shape[0], dtype=dtype)
    # Per coil and axis with 1-D ops: (N, C, D) temporaries with tiny inner axes are slow for large N.
    for i, c in enumerate(scenario.coil_centers_m):
        acc = np.zeros(pos.shape[0], dtype=dtype)
        for a in range(pos.shape[1]):
            np.subtract(pos[:, a], c[a], out=tmp, casting="same_kind")
            tmp *= tmp
            acc += tmp
        acc *= inv_ref2[i]
        np.minimum(acc, 1.0, out=acc)
        out[:, i] = acc
    return out


class RemapWeights:
    """remap_weight for one position at a time, with the scenario's constants bound once: the
    host calls it every control period, where remap_weight's (N, C) set-up would dominate."""

    def __init__(self, scenario: Scenario) -> None:
        self._centers = [tuple(float(v) for v in c) for c in scenario.coil_centers_m]
        self._inv_ref2 = [float(v) for v in 1.0 / scenario.remap_reference_m**2]
        self._coils = list(zip(self._centers, self._inv_ref2, strict=True))
        self._dim = int(scenario.dim)
        self._flat = [(*c, inv) for c, inv in self._coils]   # (cx, cy[, cz], 1 / ref^2) per coil

    def weights(self, pos_m: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Fill `out` (C,) with w = min(d_m^2, 1) at the ball position pos_m (D,); returns out."""
        out[:] = self.weights_of(pos_m.tolist())
        return out

    def weights_of(self, pos_m: list[float]) -> list[float]:
        """w = min(d_m^2, 1) per coil at the ball position `pos_m` (D floats), as floats."""
        if len(pos_m) != self._dim:
            raise ValueError(f"expected a position of {self._dim} values, got {len(pos_m)}")
        # the rigs' dimensions unrolled: one comprehension, no inner loop per coil (the host, every
        # period); the squares still summed in axis order, so the same floats as the loop below
        if self._dim == 2:
            x, y = pos_m
            return [min(((dx := x - cx) * dx + (dy := y - cy) * dy) * inv, 1.0) for cx, cy, inv in self._flat]
        if self._dim == 3:
            x, y, z = pos_m
            return [min(((dx := x - cx) * dx + (dy := y - cy) * dy + (dz := z - cz) * dz) * inv, 1.0)
                    for cx, cy, cz, inv in self._flat]
        out = []
        for c, inv in self._coils:
            d2 = 0.0   # the squares summed in axis order, as remap_weight accumulates them (not sum():
            for p, q in zip(pos_m, c, strict=True):   # 3.12's sum of floats is compensated)
                d = p - q
                d2 += d * d
            out.append(min(d2 * inv, 1.0))
        return out


def apply_remap(action: np.ndarray, pos_m: np.ndarray, scenario: Scenario, enabled: bool | None = None) -> np.ndarray:
    """Duty (N, C) from actions (N, C) (clipped to [-1, 1]) at ball positions (N, D);
    `enabled=None` follows scenario.remap.enabled, False returns the clipped action."""
    duty = np.clip(np.atleast_2d(np.asarray(action, dtype=float)), -1.0, 1.0)
    on = scenario.remap.enabled if enabled is None else enabled
    return duty * remap_weight(pos_m, scenario) if on else duty
