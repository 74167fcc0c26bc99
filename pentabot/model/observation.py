"""THE policy observation builder (SPEC §5), imported by the envs, the training export and the
host: three stacked frames of [position, velocity, time, previous action] plus the target
error, normalized, float32.

Layout (newest frame first), for D axes and C coils; `observation_layout(scenario)` names
every index:
  frame f in 0, 1, 2 (0 = newest), each 2D + 1 + C entries:
    pos   (p - workspace_center) / workspace_half_size            per axis, ~[-1, 1] inside
    vel   v / VEL_SCALE_M_S                                        per axis
    age   (t_frame - t_newest_frame) / control_period              0 for f=0, about -1, -2 for older frames
          (the frame's age in control periods: it shows dropped or late frames to the policy)
    act   the previous policy action as is (before remapping)      per coil, [-1, 1]
  then err = (target - p_newest) / workspace_half_size             per axis
obs_dim = 3 (2D + 1 + C) + D: 23 for the 2D rig, 39 for the 3D rig.
"""

from __future__ import annotations

import numpy as np

from pentabot.model.scenario import Scenario

OBS_LAYOUT_VERSION: int = 1
N_FRAMES = 3
VEL_SCALE_M_S = 0.25  # velocities are divided by this; the paper's ball moves at ~0.06-0.1 m/s on average
AXES = ("x", "y", "z")
OBS_ABS_MAX = 100.0  # the observation space bound: no entry reaches it with walls on (|v| < 25 m/s)


def observation_layout(scenario: Scenario) -> list[str]:
    """The name of every observation index, e.g. 'f0.pos_x', 'f2.act_1', 'err_y'."""
    dim, c = scenario.dim, scenario.n_coils
    axes = ("x", "y") if dim == 2 else AXES
    names: list[str] = []
    for f in range(N_FRAMES):
        names += [f"f{f}.pos_{a}" for a in axes]
        names += [f"f{f}.vel_{a}" for a in axes]
        names.append(f"f{f}.age")
        names += [f"f{f}.act_{i}" for i in range(c)]
    names += [f"err_{a}" for a in axes]
    assert len(names) == N_FRAMES * (2 * dim + 1 + c) + dim
    return names


def observation_metadata(scenario: Scenario) -> dict[str, str]:
    """Strings to store beside a policy (ONNX metadata): version, layout and normalization."""
    return {
        "obs_layout_version": str(OBS_LAYOUT_VERSION),
        "obs_layout": ",".join(observation_layout(scenario)),
        "obs_pos_center_m": ",".join(f"{x:.6g}" for x in scenario.workspace_center_m),
        "obs_pos_half_m": ",".join(f"{x:.6g}" for x in scenario.workspace_half_m),
        "obs_vel_scale_m_s": f"{VEL_SCALE_M_S:g}",
        "obs_age_unit_s": f"{scenario.control_period_s:g}",
        "scenario": scenario.name,
    }


class ObservationBuilder:
    """Builds observations (N, obs_dim) float32 from estimated states, one push per frame.

    `reset(n_envs)` forgets all frames; the first push after a reset (of all envs, or of
    `idx` via `reset_envs`) fills all three frames with that frame, as if the ball had been
    seen there before.
    """

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self.dim, self.n_coils = scenario.dim, scenario.n_coils
        self.frame_dim = 2 * self.dim + 1 + self.n_coils
        self.obs_dim = N_FRAMES * self.frame_dim + self.dim
        self.layout = observation_layout(scenario)
        self._center = scenario.workspace_center_m.astype(float)
        self._inv_half = 1.0 / scenario.workspace_half_m.astype(float)
        self._inv_period = 1.0 / scenario.control_period_s
        self.reset(1)

    def reset(self, n_envs: int) -> None:
        """Start over for `n_envs` envs (all frames empty)."""
        self.n_envs = int(n_envs)
        self._obs = np.zeros((self.n_envs, self.obs_dim), dtype=np.float32)
        self._t = np.zeros((N_FRAMES, self.n_envs))  # frame times, frame-major for 1-D ops
        self._fresh = np.ones(self.n_envs, dtype=bool)
        self._any_fresh = True

    def reset_envs(self, idx: np.ndarray) -> None:
        """Forget the frames of envs `idx` (their next push fills all three frames)."""
        self._fresh[idx] = True
        self._any_fresh = True

    def push(self, pos_m: np.ndarray, vel_m_s: np.ndarray, t_s: np.ndarray | float, prev_action: np.ndarray,
             target_m: np.ndarray, idx: np.ndarray | None = None, copy: bool = True) -> np.ndarray:
        """Add a frame (pos (n, D) m, vel (n, D) m/s, frame time t_s (n,) s, previous action
        (n, C), target (n, D) m) for all envs, or for envs `idx` (n = len(idx)); returns the
        observations of those envs, (n, obs_dim) float32 (a copy unless copy=False)."""
        fd, dim = self.frame_dim, self.dim
        if idx is None:
            obs, times, n = self._obs, self._t, self.n_envs
        else:
            obs, times, n = self._obs[idx], self._t[:, idx], len(idx)
        t = np.broadcast_to(np.asarray(t_s, dtype=float), (n,))
        obs[:, fd:N_FRAMES * fd] = obs[:, 0:(N_FRAMES - 1) * fd]
        times[1:] = times[:-1]
        times[0] = t
        # Column by column: a 1-D strided op per column is several times faster than an
        # (N, D) block op with a short inner axis when N is large.
        pos, vel, act, tgt = np.asarray(pos_m), np.asarray(vel_m_s), np.asarray(prev_action), np.asarray(target_m)
        inv_v = 1.0 / VEL_SCALE_M_S
        err0 = N_FRAMES * fd
        for a in range(dim):
            col = obs[:, a]
            np.subtract(pos[:, a], self._center[a], out=col, casting="same_kind")
            col *= np.float32(self._inv_half[a])
            col = obs[:, dim + a]
            np.multiply(vel[:, a], inv_v, out=col, casting="same_kind")
            col = obs[:, err0 + a]
            np.subtract(tgt[:, a], pos[:, a], out=col, casting="same_kind")
            col *= np.float32(self._inv_half[a])
        for i in range(self.n_coils):
            obs[:, 2 * dim + 1 + i] = act[:, i]
        fresh = self._fresh if idx is None else self._fresh[idx]
        if self._any_fresh and fresh.any():
            rows = np.flatnonzero(fresh)
            for f in range(1, N_FRAMES):
                obs[rows, f * fd:(f + 1) * fd] = obs[rows, 0:fd]
            for f in range(1, N_FRAMES):
                times[f, rows] = times[0, rows] - f * self.scenario.control_period_s
            if idx is None:
                self._fresh[:] = False
            else:
                self._fresh[idx] = False
            self._any_fresh = bool(self._fresh.any())
        obs[:, 2 * dim] = 0.0
        for f in range(1, N_FRAMES):
            col = obs[:, f * fd + 2 * dim]
            np.subtract(times[f], times[0], out=col, casting="same_kind")
            col *= np.float32(self._inv_period)
        if idx is not None:
            self._obs[idx] = obs
            self._t[:, idx] = times
        return obs.copy() if (copy and idx is None) else obs
