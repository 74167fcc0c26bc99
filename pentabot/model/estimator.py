"""The one velocity estimator, shared by the simulator's sensor model and the host: a finite
difference of successive camera positions, optionally smoothed by an exponential moving
average. Vectorized over N tracks (the host uses N = 1)."""

from __future__ import annotations

import numpy as np
from numpy.typing import DTypeLike


class VelocityEstimator:
    """v_k = s v_{k-1} + (1 - s) (p_k - p_{k-1}) / (t_k - t_{k-1}), updated on new frames only.

    `smoothing` s in [0, 1): 0 is the plain finite difference. Positions in m, times in s.
    State is stored component-major (D, N) for speed with large N; `vel` and `prev_pos` are
    (N, D) views.
    """

    def __init__(self, n: int, dim: int, smoothing: float = 0.0, dtype: DTypeLike = np.float64):
        if not 0.0 <= smoothing < 1.0:
            raise ValueError(f"smoothing must be in [0, 1), got {smoothing}")
        self.smoothing = float(smoothing)
        self._prev = np.zeros((dim, n), dtype=dtype)
        self._vel = np.zeros((dim, n), dtype=dtype)
        self._fd = np.zeros((dim, n), dtype=dtype)
        self.prev_t = np.zeros(n)

    @property
    def vel(self) -> np.ndarray:
        """The current estimate (N, D), m/s (a view, updated in place)."""
        return self._vel.T

    @property
    def prev_pos(self) -> np.ndarray:
        """The last position used (N, D), m (a view)."""
        return self._prev.T

    def reset(self, idx: np.ndarray | slice | None, pos_m: np.ndarray, t_s: float | np.ndarray = 0.0,
              vel_m_s: np.ndarray | float = 0.0) -> None:
        """Start tracks `idx` (all if None) at `pos_m` (n, D) seen at `t_s` with velocity `vel_m_s`."""
        sel = slice(None) if idx is None else idx
        self._prev[:, sel] = np.asarray(pos_m).T
        self.prev_t[sel] = t_s
        self._vel[:, sel] = np.asarray(vel_m_s).T if np.ndim(vel_m_s) else vel_m_s

    def update(self, pos_m: np.ndarray, t_s: np.ndarray | float, new: np.ndarray | None = None) -> np.ndarray:
        """Feed positions (N, D) taken at `t_s`; `new` (N,) marks tracks with a new frame
        (default all). Tracks without a new frame, or with a repeated time stamp, keep their
        estimate. Returns the velocity estimate (N, D), m/s (a view reused per call)."""
        t = np.broadcast_to(np.asarray(t_s, dtype=float), self.prev_t.shape)
        dt = t - self.prev_t
        fresh = dt > 0
        if new is not None:
            fresh &= np.asarray(new, dtype=bool)
        pos_t = np.asarray(pos_m).T  # (D, N); contiguous when pos_m is a view of a (D, N) array
        np.subtract(pos_t, self._prev, out=self._fd)
        self._fd *= np.divide(1.0, np.where(fresh, dt, 1.0)).astype(self._fd.dtype)
        if self.smoothing:
            self._fd *= 1.0 - self.smoothing
            self._fd += self.smoothing * self._vel
        if fresh.all():
            self._vel[...] = self._fd
            self._prev[...] = pos_t
            self.prev_t[...] = t
        else:
            np.copyto(self._vel, self._fd, where=fresh)
            np.copyto(self._prev, pos_t, where=fresh, casting="same_kind")
            np.copyto(self.prev_t, t, where=fresh)
        return self._vel.T

    def update_one(self, pos_m: np.ndarray, t_s: float) -> np.ndarray:
        """`update` for one track (N = 1, float64), in plain floats: the same arithmetic in the
        same order, so the same bits, without numpy's per-call overhead on a few values (the
        host calls it every frame). Returns the velocity estimate (D,), m/s (a new array)."""
        if self._vel.shape[1] != 1 or self._vel.dtype != np.float64:
            return self.update(np.asarray(pos_m, float).reshape(1, -1), t_s)[0].copy()
        t = float(t_s)
        dt = t - float(self.prev_t[0])
        if not dt > 0:
            return self._vel[:, 0].copy()   # a repeated time stamp: keep the estimate
        inv = 1.0 / dt
        pos = np.asarray(pos_m, float).ravel().tolist()
        fd = [(p - q) * inv for p, q in zip(pos, self._prev[:, 0].tolist(), strict=True)]
        if self.smoothing:
            s, keep = self.smoothing, 1.0 - self.smoothing
            fd = [f * keep + s * v for f, v in zip(fd, self._vel[:, 0].tolist(), strict=True)]
        self._vel[:, 0] = fd
        self._prev[:, 0] = pos
        self.prev_t[0] = t
        return np.array(fd)
