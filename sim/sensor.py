"""State-level camera model (SPEC §2): frames at `fps`, delivered `latency_frames` late, with
Gaussian position noise; the velocity comes from the shared estimator (sim/estimator.py),
as the host computes it. Images are the host's business (host/), not this module's."""

from __future__ import annotations

import numpy as np

from pentabot.sim.estimator import VelocityEstimator
from pentabot.sim.scenario import Scenario


class CameraModel:
    """N cameras observing N balls once per control step.

    The camera takes a frame every `frame_steps = round(1 / (fps * control_period))` control
    steps (at least 1; 100 fps at 10 ms is one frame per step) and a frame shows the true
    position `latency_frames` frames earlier, plus N(0, noise_m^2) per axis. Between frames
    the last measurement is held. `observe()` returns the measured position, the estimated
    velocity and which envs got a new frame.
    """

    def __init__(self, scenario: Scenario, n_envs: int, seed: int | None = None,
                 rng: np.random.Generator | None = None, dtype: type = np.float64):
        cam = scenario.camera
        self.scenario = scenario
        self.n_envs, self.dim = n_envs, scenario.dim
        self.dtype = np.dtype(dtype)
        self.rng = rng if rng is not None else np.random.default_rng(seed)
        self.noise_m = float(cam.noise_m)
        self.frame_steps = max(1, int(round(1.0 / (cam.fps * scenario.control_period_s))))
        self.delay_steps = int(cam.latency_frames) * self.frame_steps
        self.latency_s = self.delay_steps * scenario.control_period_s
        self._hist = np.zeros((self.delay_steps + 1, n_envs, self.dim), dtype=self.dtype)
        self._k = 0
        self._steps = np.zeros(n_envs, dtype=np.int64)
        self.pos_m = np.zeros((n_envs, self.dim), dtype=self.dtype)  # latest measurement
        self.frame_t_s = np.zeros(n_envs)  # capture time of the latest measurement
        self.estimator = VelocityEstimator(n_envs, self.dim, cam.velocity_smoothing, self.dtype)
        self._all_new = np.ones(n_envs, dtype=bool)

    def _noise(self, shape: tuple[int, ...]) -> np.ndarray:
        if self.noise_m == 0.0:
            return np.zeros(shape, dtype=self.dtype)
        return self.rng.standard_normal(shape, dtype=np.float32).astype(self.dtype, copy=False) * self.noise_m

    def reset(self, idx: np.ndarray | slice | None, pos_m: np.ndarray, t_s: float | np.ndarray = 0.0,
              vel_m_s: np.ndarray | float = 0.0) -> None:
        """Envs `idx` (all if None) start with the ball resting-seen at `pos_m` (its history filled)."""
        sel = slice(None) if idx is None else idx
        self._hist[:, sel] = pos_m
        count = self.pos_m[sel].shape[0]
        self.pos_m[sel] = np.asarray(pos_m) + self._noise((count, self.dim))
        self.frame_t_s[sel] = t_s
        self._steps[sel] = 0
        self.estimator.reset(sel, self.pos_m[sel], t_s, vel_m_s)

    def observe(self, true_pos_m: np.ndarray, t_s: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Record the true positions (N, D) at time `t_s` (after a step); return
        (measured pos (N, D), estimated vel (N, D), new_frame (N,)). Buffers are reused."""
        size = self._hist.shape[0]
        self._k += 1
        self._hist[self._k % size] = true_pos_m
        self._steps += 1
        src = self._hist[(self._k - self.delay_steps) % size]
        t_frame = np.asarray(t_s, dtype=float) - self.latency_s
        if self.frame_steps == 1:
            new = self._all_new
            np.add(src, self._noise(src.shape), out=self.pos_m)
            self.frame_t_s[...] = t_frame
        else:
            new = (self._steps % self.frame_steps) == 0
            if new.any():
                self.pos_m[new] = src[new] + self._noise((int(new.sum()), self.dim))
                self.frame_t_s[new] = np.broadcast_to(t_frame, new.shape)[new]
        vel = self.estimator.update(self.pos_m, self.frame_t_s, new)
        return self.pos_m, vel, new
