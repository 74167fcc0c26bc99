"""State-level camera model (SPEC §2): frames at `fps`, delivered `latency_frames` late, with
Gaussian position noise, dropped frames and false detections; position and velocity come from
the shared estimator (model/estimator.py) the host runs: the gated tracker (BallTracker) when one
is attached, else the raw detection and the finite-difference velocity. Images are the host's
business (host/), not this module's."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import DTypeLike

from pentabot.model.estimator import BallTracker, VelocityEstimator
from pentabot.model.scenario import Scenario


class CameraModel:
    """N cameras observing N balls once per control step.

    The camera takes a frame every `frame_steps = round(1 / (fps * control_period))` control
    steps (at least 1; 100 fps at 10 ms is one frame per step) and a frame shows the true
    position `latency_frames` frames earlier, plus N(0, noise_m^2) per axis. Between frames
    the last measurement is held. With `drop_prob` a frame is lost (no detection: the host
    holds its last estimate, so does this model, and the velocity estimator skips it); with
    `outlier_prob` a detection is a false one, uniform over the workspace box (a reflection,
    a speck). `observe()` returns the estimated position and velocity and which envs got a new
    frame: with `tracker` (the host's BallTracker for N tracks, `make_tracker`) its filtered
    position and velocity, fed the detections as the host feeds it (a dropped frame is no new
    frame; false detections meet its gate); without, the raw detection and the finite
    difference of `VelocityEstimator`, which takes false detections as they come. `pos_m` is
    always the raw detection.
    """

    def __init__(self, scenario: Scenario, n_envs: int, seed: int | None = None,
                 rng: np.random.Generator | None = None, dtype: DTypeLike = np.float64,
                 max_latency_frames: int = 0, tracker: BallTracker | None = None):
        cam = scenario.camera
        self.scenario = scenario
        self.n_envs, self.dim = n_envs, scenario.dim
        self.dtype: np.dtype[Any] = np.dtype(dtype)
        self.rng = rng if rng is not None else np.random.default_rng(seed)
        self.noise_m = float(cam.noise_m)
        self.drop_prob = float(cam.drop_prob)
        self.outlier_prob = float(cam.outlier_prob)
        self._lo = scenario.workspace_lo_m.astype(self.dtype)[:, None]
        self._size = scenario.workspace_size_m.astype(self.dtype)[:, None]
        self.frame_steps = max(1, int(round(1.0 / (cam.fps * scenario.control_period_s))))
        self.delay_steps = int(cam.latency_frames) * self.frame_steps
        self.latency_s = self.delay_steps * scenario.control_period_s
        # Per-env camera (domain randomization, set_variation): None = every env as the scenario says.
        self._var: dict[str, np.ndarray] | None = None
        size = max(self.delay_steps, int(max_latency_frames) * self.frame_steps) + 1
        # Component-major (D, N) storage: copies from the physics state are contiguous.
        self._hist = np.zeros((size, self.dim, n_envs), dtype=self.dtype)
        self._k = 0
        self._steps = np.zeros(n_envs, dtype=np.int64)
        self._pos = np.zeros((self.dim, n_envs), dtype=self.dtype)
        self.frame_t_s = np.zeros(n_envs)  # capture time of the latest measurement
        self.estimator = VelocityEstimator(n_envs, self.dim, cam.velocity_smoothing, self.dtype)
        self._all_new = np.ones(n_envs, dtype=bool)
        if tracker is not None and (tracker.n, tracker.dim) != (n_envs, self.dim):
            raise ValueError(f"tracker has {tracker.n} tracks of dim {tracker.dim}, camera {n_envs} of {self.dim}")
        self.tracker = tracker

    @property
    def pos_m(self) -> np.ndarray:
        """The latest measured positions (N, D), m (a view, updated in place)."""
        return self._pos.T

    @property
    def est_pos_m(self) -> np.ndarray:
        """The estimated positions (N, D), m, what a controller observes: the tracker's, or the
        raw detection without one (a view, updated in place)."""
        return self.pos_m if self.tracker is None else self.tracker.pos

    @property
    def est_vel_m_s(self) -> np.ndarray:
        """The estimated velocities (N, D), m/s: the tracker's, or the finite difference (a view)."""
        return self.estimator.vel if self.tracker is None else self.tracker.vel

    def _noise(self, shape: tuple[int, ...]) -> np.ndarray:
        if self.noise_m == 0.0:
            return np.zeros(shape, dtype=self.dtype)
        noise = self.rng.standard_normal(shape, dtype=np.float32)
        noise *= np.float32(self.noise_m)
        return noise.astype(self.dtype, copy=False)

    def set_variation(self, idx: np.ndarray, noise_m: np.ndarray, latency_frames: np.ndarray, drop_prob: np.ndarray,
                      outlier_prob: np.ndarray) -> None:
        """Give envs `idx` their own camera (arrays of len(idx)): noise std (m), latency (frames,
        at most the constructor's max_latency_frames), the chance that a frame is dropped (the last
        measurement is held, its age grows) and that a detection is a false one, uniform over the
        workspace box (a reflection, a speck). Call before `reset` of those envs."""
        n = self.n_envs
        if self._var is None:
            self._var = {
                "noise_m": np.full(n, self.noise_m), "delay": np.full(n, self.delay_steps, dtype=np.int64),
                "drop": np.zeros(n), "outlier": np.zeros(n),
            }
        v = self._var
        delay = np.asarray(latency_frames, dtype=np.int64) * self.frame_steps
        if delay.max(initial=0) >= self._hist.shape[0]:
            raise ValueError(f"latency {int(delay.max()) // self.frame_steps} frames exceeds max_latency_frames")
        v["noise_m"][idx], v["delay"][idx] = noise_m, delay
        v["drop"][idx], v["outlier"][idx] = drop_prob, outlier_prob

    def reset(self, idx: np.ndarray | slice | None, pos_m: np.ndarray, t_s: float | np.ndarray = 0.0,
              vel_m_s: np.ndarray | float = 0.0) -> None:
        """Envs `idx` (all if None) start with the ball resting-seen at `pos_m` (n, D) (history filled)."""
        sel = slice(None) if idx is None else idx
        pos_t = np.asarray(pos_m).T
        self._hist[:, :, sel] = pos_t
        count = self._pos[:, sel].shape[1]
        self._pos[:, sel] = pos_t + self._noise((self.dim, count))
        self.frame_t_s[sel] = t_s
        self._steps[sel] = 0
        self.estimator.reset(sel, self._pos[:, sel].T, t_s, vel_m_s)
        if self.tracker is not None:
            self.tracker.reset(sel, self._pos[:, sel].T, t_s, vel_m_s)

    def observe(self, true_pos_m: np.ndarray, t_s: np.ndarray | float, accel_m_s2: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Record the true positions (N, D) at time `t_s` (after a step); return
        (estimated pos (N, D), estimated vel (N, D), new_frame (N,)), views updated in place.
        `accel_m_s2` (N, D): the acceleration the controller knows acted over the frame interval,
        the tracker's input (None for a policy, as on the host)."""
        size = self._hist.shape[0]
        self._k += 1
        self._hist[self._k % size] = np.asarray(true_pos_m).T
        self._steps += 1
        if self._var is not None:
            return self._estimate(self._observe_varied(t_s), accel_m_s2)
        src = self._hist[(self._k - self.delay_steps) % size]
        t_frame = np.asarray(t_s, dtype=float) - self.latency_s
        if self.frame_steps == 1 and not (self.drop_prob or self.outlier_prob):
            new = self._all_new
            np.add(src, self._noise(src.shape), out=self._pos)
            self.frame_t_s[...] = t_frame
        else:
            new = (self._steps % self.frame_steps) == 0 if self.frame_steps > 1 else self._all_new.copy()
            if self.drop_prob:
                new &= self.rng.random(self.n_envs) >= self.drop_prob
            if new.any():
                meas = src[:, new] + self._noise((self.dim, int(new.sum())))
                if self.outlier_prob:
                    false = self.rng.random(meas.shape[1]) < self.outlier_prob
                    if false.any():
                        spot = self._false_detections(int(false.sum()))
                        meas[:, false] = spot.astype(self.dtype)
                self._pos[:, new] = meas
                self.frame_t_s[new] = np.broadcast_to(t_frame, new.shape)[new]
        return self._estimate(new, accel_m_s2)

    def _estimate(self, new: np.ndarray, accel_m_s2: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Feed this step's detections (`new`: which envs have a new frame) to the estimator."""
        if self.tracker is not None:
            pos, vel = self.tracker.update(self._pos.T, self.frame_t_s, new, accel_m_s2)
            return pos, vel, new
        vel = self.estimator.update(self._pos.T, self.frame_t_s, new)
        return self._pos.T, vel, new

    def _false_detections(self, count: int) -> np.ndarray:
        """`count` false detections (D, count), uniform over the workspace box."""
        return self._lo + self._size * self.rng.random((self.dim, count))

    def _observe_varied(self, t_s: np.ndarray | float) -> np.ndarray:
        """observe()'s frame for cameras that differ per env (set_variation); returns new_frame (N,)."""
        v, n, size = self._var, self.n_envs, self._hist.shape[0]
        assert v is not None, "set_variation() first"
        cols = np.arange(n)
        delay = v["delay"]  # reset() filled the whole history, so a young env sees its start position
        src = self._hist[(self._k - delay) % size, :, cols].T  # (D, N)
        new = np.ones(n, dtype=bool) if self.frame_steps == 1 else (self._steps % self.frame_steps) == 0
        new &= self.rng.random(n) >= v["drop"]
        noise = self.rng.standard_normal((self.dim, n)) * v["noise_m"]
        meas = src + noise
        out = self.rng.random(n) < v["outlier"]
        if out.any():
            meas[:, out] = self._false_detections(int(out.sum()))
        self._pos[:, new] = meas[:, new]
        # Frames from before a reset carry the reset's time stamp (the estimator then holds its estimate).
        t_now = np.broadcast_to(np.asarray(t_s, dtype=float), (n,))
        t_frame = np.maximum(t_now - delay * self.scenario.control_period_s, 0.0)
        self.frame_t_s[new] = t_frame[new]
        return new
