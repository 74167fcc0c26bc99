"""The one velocity estimator, shared by the simulator's sensor model and the host: a finite
difference of successive camera positions, optionally smoothed by an exponential moving
average. Vectorized over N tracks (the host uses N = 1)."""

from __future__ import annotations

import numpy as np


class VelocityEstimator:
    """v_k = s v_{k-1} + (1 - s) (p_k - p_{k-1}) / (t_k - t_{k-1}), updated on new frames only.

    `smoothing` s in [0, 1): 0 is the plain finite difference. Positions in m, times in s.
    """

    def __init__(self, n: int, dim: int, smoothing: float = 0.0, dtype: type = np.float64):
        if not 0.0 <= smoothing < 1.0:
            raise ValueError(f"smoothing must be in [0, 1), got {smoothing}")
        self.smoothing = float(smoothing)
        self.prev_pos = np.zeros((n, dim), dtype=dtype)
        self.prev_t = np.zeros(n)
        self.vel = np.zeros((n, dim), dtype=dtype)
        self._fd = np.zeros((n, dim), dtype=dtype)

    def reset(self, idx: np.ndarray | slice | None, pos_m: np.ndarray, t_s: float | np.ndarray = 0.0,
              vel_m_s: np.ndarray | float = 0.0) -> None:
        """Start tracks `idx` (all if None) at `pos_m` seen at `t_s` with velocity `vel_m_s`."""
        sel = slice(None) if idx is None else idx
        self.prev_pos[sel] = pos_m
        self.prev_t[sel] = t_s
        self.vel[sel] = vel_m_s

    def update(self, pos_m: np.ndarray, t_s: np.ndarray | float, new: np.ndarray | None = None) -> np.ndarray:
        """Feed positions (N, D) taken at `t_s`; `new` (N,) marks tracks with a new frame
        (default all). Returns the velocity estimate (N, D), m/s (a buffer reused per call)."""
        t = np.broadcast_to(np.asarray(t_s, dtype=float), self.prev_t.shape)
        dt = t - self.prev_t
        fresh = dt > 0
        if new is not None:
            fresh &= np.asarray(new, dtype=bool)
        np.subtract(pos_m, self.prev_pos, out=self._fd)
        # tracks without a new frame (or with a repeated timestamp) keep their estimate
        inv_dt = np.divide(1.0, np.where(fresh, dt, 1.0)).astype(self._fd.dtype)
        for a in range(self._fd.shape[1]):  # 1-D ops: fast for large N
            self._fd[:, a] *= inv_dt
        if self.smoothing:
            self._fd *= 1.0 - self.smoothing
            self._fd += self.smoothing * self.vel
        if fresh.all():
            self.vel[...] = self._fd
            self.prev_pos[...] = pos_m
            self.prev_t[...] = t
        else:
            mask = fresh[:, None]
            np.copyto(self.vel, self._fd, where=mask)
            np.copyto(self.prev_pos, pos_m, where=mask, casting="same_kind")
            np.copyto(self.prev_t, t, where=fresh)
        return self.vel
