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

Version 2 (the adaptive policies) appends, after version 1's entries, what a memoryless policy
needs to adapt to a plant that differs from the nominal one (weaker field, heavier ball, ...):
    int   leaky integral of err (clipped to +-INT_ERR_CLIP per step), in units of
          err * INT_GAIN_S / s, decaying with INT_LEAK_S, clipped to +-INT_MAX   per axis
    ema   exponential moving average of the previous action over EMA_TAU_S      per coil
so obs_dim = v1 + D + C: 27 in 2D, 47 in 3D. Version 2's first entries ARE version 1's: the
extension (ObservationExtension) is a function of the sequence of version-1 observations, so a
controller can build it from the version-1 observation the bench and the host hand it.

Version 3 appends, after version 2's entries, a longer history than the three stacked frames:
the newest frame's position and the previous action of earlier control steps,
    h{L}.pos  f0.pos of the observation L control steps ago                 per axis
    h{L}.act  f0.act of the observation L control steps ago                 per coil
for L = 3 .. 2 + HISTORY_STEPS (steps 0, 1, 2 are the stacked frames already), so 3 + HISTORY_STEPS
steps in all. With a camera latency the policy does not know, the response of the ball to its own
past actions over ~0.1 s is what shows the latency (three frames, 30 ms, are shorter than the
bench's 3-frame latency plus the coils' lag). A fresh start fills the history with the first
observation, as the builder fills its frames. obs_dim = v2 + HISTORY_STEPS (D + C): 59 in 2D,
111 in 3D.
"""

from __future__ import annotations

from array import array

import numpy as np

from pentabot.model.scenario import Scenario

OBS_LAYOUT_VERSION: int = 2  # what training builds by default (version 3 is asked for: obs_version)
SUPPORTED_VERSIONS: tuple[int, ...] = (1, 2, 3)
BASE_VERSION = 1  # what ObservationBuilder builds unless told otherwise (bench, host): v2 extends it
N_FRAMES = 3
INT_GAIN_S = 0.5  # the integral gains err * dt / INT_GAIN_S per step: a steady error e settles at e * LEAK / GAIN
INT_LEAK_S = 5.0  # leak time constant: old errors (a transit between targets) are forgotten within seconds
INT_ERR_CLIP = 0.25  # per-step error clip (relative to the half workspace): transits do not wind it up
INT_MAX = 3.0
EMA_TAU_S = 0.3
HISTORY_STEPS = 8  # version 3: control steps of (position, action) history past the stacked frames
VEL_SCALE_M_S = 0.25  # velocities are divided by this; the paper's ball moves at ~0.06-0.1 m/s on average
AXES = ("x", "y", "z")
OBS_ABS_MAX = 100.0  # the observation space bound: no entry reaches it with walls on (|v| < 25 m/s)
BLOCK_MAX_ENVS = 16  # ObservationBuilder.push: up to this many envs in whole blocks, more column by column


def _check_version(version: int) -> int:
    if int(version) not in SUPPORTED_VERSIONS:
        raise ValueError(f"observation layout version {version} is not one of {SUPPORTED_VERSIONS}")
    return int(version)


def observation_layout(scenario: Scenario, version: int = BASE_VERSION) -> list[str]:
    """The name of every observation index, e.g. 'f0.pos_x', 'f2.act_1', 'err_y' ('int_x', 'ema_act_0' in v2)."""
    version = _check_version(version)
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
    if version >= 2:
        names += [f"int_{a}" for a in axes]
        names += [f"ema_act_{i}" for i in range(c)]
    if version >= 3:
        for lag in range(N_FRAMES, N_FRAMES + HISTORY_STEPS):
            names += [f"h{lag}.pos_{a}" for a in axes]
            names += [f"h{lag}.act_{i}" for i in range(c)]
    return names


def observation_metadata(scenario: Scenario, version: int = OBS_LAYOUT_VERSION) -> dict[str, str]:
    """Strings to store beside a policy (ONNX metadata): version, layout and normalization."""
    return {
        "obs_layout_version": str(version),
        "obs_layout": ",".join(observation_layout(scenario, version)),
        "obs_pos_center_m": ",".join(f"{x:.6g}" for x in scenario.workspace_center_m),
        "obs_pos_half_m": ",".join(f"{x:.6g}" for x in scenario.workspace_half_m),
        "obs_vel_scale_m_s": f"{VEL_SCALE_M_S:g}",
        "obs_age_unit_s": f"{scenario.control_period_s:g}",
        **({"obs_int": f"gain {INT_GAIN_S:g} s, leak {INT_LEAK_S:g} s, err clip {INT_ERR_CLIP:g}, max {INT_MAX:g}",
            "obs_ema_tau_s": f"{EMA_TAU_S:g}"} if version >= 2 else {}),
        **({"obs_history": f"f0.pos and f0.act of control steps {N_FRAMES}..{N_FRAMES + HISTORY_STEPS - 1} ago"}
           if version >= 3 else {}),
        "scenario": scenario.name,
    }


def observation_dim(scenario: Scenario, version: int = BASE_VERSION) -> int:
    """The observation width of a layout version for a scenario."""
    return len(observation_layout(scenario, version))


class ObservationExtension:
    """The entries a version-2 (or 3) layout appends to version 1's (integral of the error,
    moving average of the action; in version 3 the position and action history) for N envs,
    computed from the version-1 observations alone, one `extend` per control step.

    The first `extend` after `reset` (all envs) or `reset_envs(idx)` starts the integral at 0,
    the average at that observation's previous action and the history at that observation.
    """

    def __init__(self, scenario: Scenario, n_envs: int = 1, version: int = 2):
        self.version = _check_version(version)
        if self.version < 2:
            raise ValueError("version 1 has no extension")
        self.dim, self.n_coils = scenario.dim, scenario.n_coils
        self.base_dim = observation_dim(scenario, 1)
        # version 3's history: rows of (f0.pos, f0.act), newest first, steps 0 .. N_FRAMES + HISTORY_STEPS - 1
        self.history_steps = HISTORY_STEPS if self.version >= 3 else 0
        self._hist_len = N_FRAMES + self.history_steps if self.history_steps else 0
        self.extra_dim = observation_dim(scenario, self.version) - self.base_dim
        self._err0 = self.base_dim - self.dim
        self._act0 = 2 * self.dim + 1
        dt = scenario.control_period_s
        self._int_step = np.float32(dt / INT_GAIN_S)
        self._leak = np.float32(np.exp(-dt / INT_LEAK_S))
        self._alpha = np.float32(1.0 - np.exp(-dt / EMA_TAU_S))
        # extend_one's constants as Python floats (the float32 values exactly)
        self._int_step_f, self._leak_f, self._alpha_f = float(self._int_step), float(self._leak), float(self._alpha)
        self.reset(n_envs)

    def reset(self, n_envs: int) -> None:
        """Start over for `n_envs` envs."""
        self.n_envs = int(n_envs)
        self.integral = np.zeros((self.n_envs, self.dim), dtype=np.float32)
        self.ema = np.zeros((self.n_envs, self.n_coils), dtype=np.float32)
        self.history = np.zeros((self.n_envs, self._hist_len, self.dim + self.n_coils), dtype=np.float32)
        self._fresh = np.ones(self.n_envs, dtype=bool)
        self._any_fresh = True

    def _now(self, base: np.ndarray) -> np.ndarray:
        """This step's history row per env (n, D + C): the newest frame's position and the previous action."""
        return np.concatenate([base[:, 0:self.dim], base[:, self._act0:self._act0 + self.n_coils]], axis=1)

    def _history_out(self, hist: np.ndarray) -> np.ndarray:
        """The appended history entries (n, HISTORY_STEPS (D + C)) of history rows (n, steps, D + C)."""
        return hist[:, N_FRAMES:].reshape(hist.shape[0], -1)

    def reset_envs(self, idx: np.ndarray) -> None:
        """Envs `idx` start over at their next `extend`."""
        self._fresh[idx] = True
        self._any_fresh = True

    def extend(self, base_obs: np.ndarray, idx: np.ndarray | None = None) -> np.ndarray:
        """Version-1 observations (n, base_dim) of all envs (or of envs `idx`) -> version-2 (n, base_dim + D + C)."""
        base = np.asarray(base_obs, dtype=np.float32)
        if base.ndim != 2 or base.shape[1] != self.base_dim:
            raise ValueError(f"expected version-1 observations of width {self.base_dim}, got shape {base.shape}")
        if idx is None and base.shape[0] == self.n_envs:
            return self._extend_all(base)
        sel = slice(None) if idx is None else idx
        integ, ema, fresh = self.integral[sel], self.ema[sel], self._fresh[sel]
        # np.minimum/np.maximum, not np.clip: the same values (NaN too), without np.clip's Python
        # overhead, which is most of the cost for one env (the host, every cycle)
        err = np.minimum(np.maximum(base[:, self._err0:self._err0 + self.dim], -INT_ERR_CLIP), INT_ERR_CLIP)
        act = base[:, self._act0:self._act0 + self.n_coils]
        integ *= self._leak
        integ += err * self._int_step
        np.minimum(np.maximum(integ, -INT_MAX, out=integ), INT_MAX, out=integ)
        ema += self._alpha * (act - ema)
        if fresh.any():
            integ[fresh] = 0.0
            ema[fresh] = act[fresh]
        self.integral[sel], self.ema[sel] = integ, ema
        parts = [base, integ, ema]
        if self.history_steps:
            hist = self.history[sel]
            hist[:, 1:] = hist[:, :-1].copy()
            hist[:, 0] = now = self._now(base)
            if fresh.any():
                hist[fresh] = now[fresh][:, None, :]
            self.history[sel] = hist
            parts.append(self._history_out(hist))
        self._fresh[sel] = False
        self._any_fresh = bool(self._fresh.any())
        return np.concatenate(parts, axis=1)

    def _extend_all(self, base: np.ndarray) -> np.ndarray:
        """`extend` of every env (a policy on the host, every cycle): the same float32 operations
        in the same order on the state arrays in place, without the indexing, the write-backs and
        the fresh-row search of the general path (tests compare the two bit for bit)."""
        integ, ema = self.integral, self.ema
        err = np.maximum(base[:, self._err0:self._err0 + self.dim], -INT_ERR_CLIP)
        np.minimum(err, INT_ERR_CLIP, out=err)
        act = base[:, self._act0:self._act0 + self.n_coils]
        integ *= self._leak
        err *= self._int_step
        integ += err
        np.minimum(np.maximum(integ, -INT_MAX, out=integ), INT_MAX, out=integ)
        step = act - ema
        step *= self._alpha
        ema += step
        hist = self.history
        if self.history_steps:
            hist[:, 1:] = hist[:, :-1].copy()
            hist[:, 0, :self.dim] = base[:, 0:self.dim]
            hist[:, 0, self.dim:] = act
        if self._any_fresh:
            fresh = self._fresh
            integ[fresh] = 0.0
            ema[fresh] = act[fresh]
            if self.history_steps:
                hist[fresh] = hist[fresh, 0:1]
            fresh[:] = False
            self._any_fresh = False
        if self.history_steps:
            return np.concatenate([base, integ, ema, self._history_out(hist)], axis=1)
        return np.concatenate([base, integ, ema], axis=1)


    def extend_one(self, base: list[float]) -> list[float]:
        """`extend` of a one-env extension for one version-1 observation, as the floats of its
        base_dim float32 values -> the D + C entries appended (integral, average), float32 values
        as floats. The same float32 operations in the same order as `_extend_all`, bit for bit
        (tests compare them), in Python floats instead of a dozen numpy calls on one row (the
        host, every cycle): each step's results are rounded to float32 together through an
        array('f') (out of range: +-inf, as numpy; a float32 sum, difference or product computed
        in double and rounded once is the float32 result: 53 >= 2 * 24 + 2 bits)."""
        if self.n_envs != 1:
            raise ValueError(f"extend_one is for an extension of one env, this one has {self.n_envs}")
        if len(base) != self.base_dim:
            raise ValueError(f"expected a version-1 observation of width {self.base_dim}, got {len(base)}")
        dim, e0 = self.dim, self._err0
        act = base[self._act0:self._act0 + self.n_coils]
        fresh = self._any_fresh
        if fresh:   # as _extend_all: the integral starts at 0, the average at this action
            integ, ema = [0.0] * dim, act
            self._fresh[0] = False
            self._any_fresh = False
        else:
            integ0, ema0 = self.integral[0].tolist(), self.ema[0].tolist()
            leak, step, alpha, clip, top = self._leak_f, self._int_step_f, self._alpha_f, INT_ERR_CLIP, INT_MAX
            t = []
            for a in range(dim):
                t.append(integ0[a] * leak)
            for a in range(dim):
                # np.maximum / np.minimum as comparisons that keep a NaN (Python's min/max may drop it)
                e = base[e0 + a]
                t.append((-clip if e < -clip else clip if e > clip else e) * step)
            for m, x in zip(ema0, act, strict=True):
                t.append(x - m)
            r1 = array("f", t)
            t = []
            for a in range(dim):
                t.append(r1[a] + r1[dim + a])
            for d in r1[2 * dim:]:
                t.append(d * alpha)
            r2 = array("f", t)
            integ = []
            for x in r2[:dim]:
                integ.append(-top if x < -top else top if x > top else x)
            t = []
            for m, d in zip(ema0, r2[dim:], strict=True):
                t.append(m + d)
            ema = array("f", t).tolist()
        self.integral[0] = integ
        self.ema[0] = ema
        if not self.history_steps:
            return integ + ema
        hist = self.history[0]   # copies of float32 values: the array path's bits whatever the route
        if fresh:
            hist[:] = base[0:dim] + act
        else:
            hist[1:] = hist[:-1].copy()
            hist[0] = base[0:dim] + act
        return integ + ema + hist[N_FRAMES:].ravel().tolist()


class PolicyObservation:
    """A policy's observation (1, obs_dim) of its layout `version` from what a caller hands it:
    the version-1 observation (bench, host), extended here, or one already of that version.
    `reset()` before each run (it restarts the version-2 integral and average)."""

    def __init__(self, scenario: Scenario, version: int):
        self.version = _check_version(version)
        self.obs_dim = observation_dim(scenario, self.version)
        self.base_dim = observation_dim(scenario, 1)
        self._extension = ObservationExtension(scenario, 1, self.version) if self.version >= 2 else None

    def reset(self) -> None:
        """Forget the history (a new run)."""
        if self._extension is not None:
            self._extension.reset(1)

    def into(self, obs: np.ndarray, out: np.ndarray) -> None:
        """Write the policy's observation of `obs` into `out` (obs_dim,) float32 (a policy's bound
        input row): what `__call__` gives, without its arrays for the version-1 observation
        (base_dim,) a version-2 policy is handed every cycle (ObservationExtension.extend_one)."""
        ext = self._extension
        if ext is not None and isinstance(obs, np.ndarray) and obs.shape == (self.base_dim,) \
                and obs.dtype == np.float32:
            row = obs.tolist()
            out[:] = row + ext.extend_one(row)
        else:
            out[:] = self(obs).reshape(-1)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """(1, width) float32 -> (1, obs_dim) float32; ValueError for a width it cannot use."""
        obs = np.asarray(obs, np.float32).reshape(1, -1)
        width = obs.shape[1]
        if width == self.obs_dim:
            return obs
        if self._extension is not None and width == self.base_dim:
            return self._extension.extend(obs)
        if self._extension is None and width > self.base_dim:
            return obs[:, :self.base_dim]  # a newer layout starts with version 1's entries
        raise ValueError(f"observation has {width} values, expected {self.obs_dim} or {self.base_dim}")


class ObservationBuilder:
    """Builds observations (N, obs_dim) float32 from estimated states, one push per frame.

    `reset(n_envs)` forgets all frames; the first push after a reset (of all envs, or of
    `idx` via `reset_envs`) fills all three frames with that frame, as if the ball had been
    seen there before. `version` picks the layout (module docstring); the bench and the host
    build version 1, which a version-2 policy extends itself (ObservationExtension).
    """

    def __init__(self, scenario: Scenario, version: int = BASE_VERSION):
        self.scenario = scenario
        self.version = _check_version(version)
        self.dim, self.n_coils = scenario.dim, scenario.n_coils
        self.frame_dim = 2 * self.dim + 1 + self.n_coils
        self.base_dim = N_FRAMES * self.frame_dim + self.dim
        self.layout = observation_layout(scenario, self.version)
        self.obs_dim = len(self.layout)
        self.extension = ObservationExtension(scenario, 1, self.version) if self.version >= 2 else None
        self._center = scenario.workspace_center_m.astype(float)
        self._inv_half32 = (1.0 / scenario.workspace_half_m.astype(float)).astype(np.float32)
        self._inv_period32 = np.float32(1.0 / scenario.control_period_s)
        # push_one's constants as Python floats (the float32 values exactly)
        self._center_f = [float(x) for x in self._center]
        self._inv_half_f = [float(x) for x in self._inv_half32]
        self._inv_period_f = float(self._inv_period32)
        self.reset(1)

    def reset(self, n_envs: int) -> None:
        """Start over for `n_envs` envs (all frames empty)."""
        self.n_envs = int(n_envs)
        self._obs = np.zeros((self.n_envs, self.base_dim), dtype=np.float32)
        self._t = np.zeros((N_FRAMES, self.n_envs))  # frame times, frame-major for 1-D ops
        self._fresh = np.ones(self.n_envs, dtype=bool)
        self._any_fresh = True
        # push_one's state (row, frame times) as floats; while set, it is newer than _obs and _t
        self._one: tuple[list[float], list[float]] | None = None
        if self.extension is not None:
            self.extension.reset(self.n_envs)

    def reset_envs(self, idx: np.ndarray) -> None:
        """Forget the frames of envs `idx` (their next push fills all three frames)."""
        if self._one is not None:
            self._obs[0], self._t[:, 0] = self._one
            self._one = None
        self._fresh[idx] = True
        self._any_fresh = True
        if self.extension is not None:
            self.extension.reset_envs(idx)

    def push(self, pos_m: np.ndarray, vel_m_s: np.ndarray, t_s: np.ndarray | float, prev_action: np.ndarray,
             target_m: np.ndarray, idx: np.ndarray | None = None, copy: bool = True) -> np.ndarray:
        """Add a frame (pos (n, D) m, vel (n, D) m/s, frame time t_s (n,) s, previous action
        (n, C), target (n, D) m) for all envs, or for envs `idx` (n = len(idx)); returns the
        observations of those envs, (n, obs_dim) float32 (a copy unless copy=False)."""
        fd, dim = self.frame_dim, self.dim
        if self._one is not None:   # the arrays take up what push_one left in floats
            self._obs[0], self._t[:, 0] = self._one
            self._one = None
        if idx is None:
            obs, times, n = self._obs, self._t, self.n_envs
        else:
            obs, times, n = self._obs[idx], self._t[:, idx], len(idx)
        obs[:, fd:N_FRAMES * fd] = obs[:, 0:(N_FRAMES - 1) * fd]
        times[1:] = times[:-1]
        times[0] = t_s   # a scalar or (n,): broadcast on assignment
        pos, vel, act, tgt = np.asarray(pos_m), np.asarray(vel_m_s), np.asarray(prev_action), np.asarray(target_m)
        err0 = N_FRAMES * fd
        if n <= BLOCK_MAX_ENVS:
            # Few envs (the host: one): whole blocks, a handful of numpy calls in all. Same
            # arithmetic, same order and same casts as the column path below: the same bits.
            np.subtract(pos, self._center, out=obs[:, 0:dim], casting="same_kind")
            obs[:, 0:dim] *= self._inv_half32
            np.multiply(vel, 1.0 / VEL_SCALE_M_S, out=obs[:, dim:2 * dim], casting="same_kind")
            obs[:, 2 * dim + 1:fd] = act
            np.subtract(tgt, pos, out=obs[:, err0:err0 + dim], casting="same_kind")
            obs[:, err0:err0 + dim] *= self._inv_half32
        else:
            # Many envs: column by column. A 1-D strided op per column is several times faster
            # than an (N, D) block op with a short inner axis when N is large.
            inv_v = 1.0 / VEL_SCALE_M_S
            for a in range(dim):
                col = obs[:, a]
                np.subtract(pos[:, a], self._center[a], out=col, casting="same_kind")
                col *= self._inv_half32[a]
                col = obs[:, dim + a]
                np.multiply(vel[:, a], inv_v, out=col, casting="same_kind")
                col = obs[:, err0 + a]
                np.subtract(tgt[:, a], pos[:, a], out=col, casting="same_kind")
                col *= self._inv_half32[a]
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
        if n <= BLOCK_MAX_ENVS:
            ages = obs[:, fd + 2 * dim:N_FRAMES * fd:fd]   # the age entries of frames 1, 2
            np.subtract(times[1:].T, times[0][:, None], out=ages, casting="same_kind")
            ages *= self._inv_period32
        else:
            for f in range(1, N_FRAMES):
                col = obs[:, f * fd + 2 * dim]
                np.subtract(times[f], times[0], out=col, casting="same_kind")
                col *= self._inv_period32
        if idx is not None:
            self._obs[idx] = obs
            self._t[:, idx] = times
        if self.extension is not None:
            return self.extension.extend(obs, idx)  # a new array
        return obs.copy() if (copy and idx is None) else obs

    def push_one(self, pos_m: np.ndarray, vel_m_s: np.ndarray, t_s: float, prev_action: np.ndarray,
                 target_m: np.ndarray) -> np.ndarray:
        """`push` for a builder of one env (the host, every cycle): pos (D,) m, vel (D,) m/s, frame
        time t_s s, previous action (C,), target (D,) m -> the observation (obs_dim,) float32, a
        copy. The same values as `push(pos[None], ...)[0]`, bit for bit (tests compare them), in
        Python floats instead of a dozen numpy calls on one row: every entry is rounded to float32
        where push rounds it (the products of float32 values are exact in double, so rounding
        them once, when the row is stored, gives float32 arithmetic's result).
        Version 2 (the extension) goes through `push`."""
        if self.n_envs != 1:
            raise ValueError(f"push_one is for a builder of one env, this one has {self.n_envs} (reset(1) first)")
        if self.extension is not None:
            return self.push(np.asarray(pos_m)[None], np.asarray(vel_m_s)[None], np.array([t_s]),
                             np.asarray(prev_action)[None], np.asarray(target_m)[None])[0]
        dim, fd = self.dim, self.frame_dim
        pos, vel, act, tgt = _floats(pos_m), _floats(vel_m_s), _floats(prev_action), _floats(target_m)
        t = float(t_s)
        if self._one is None:
            frames, times = self._obs[0].tolist(), self._t[:, 0].tolist()
        else:
            frames, times = self._one
        fresh = self._any_fresh and bool(self._fresh[0])
        if fresh:   # as push: the older frames are this one, seen one and two periods before
            period = self.scenario.control_period_s
            times = [t - f * period for f in range(N_FRAMES)]
        else:
            times = [t] + times[:N_FRAMES - 1]
        if len(pos) != dim or len(tgt) != dim or len(vel) != dim or len(act) != self.n_coils:
            raise ValueError(f"expected {dim} positions, targets and velocities and {self.n_coils} actions, got "
                             f"{len(pos)}, {len(tgt)}, {len(vel)} and {len(act)}")
        # push's first rounding to float32: the differences (computed in double there too). Plain
        # loops, not comprehensions: on one row their set-up is most of the cost (every cycle).
        diffs = []
        for p, c in zip(pos, self._center_f, strict=True):
            diffs.append(p - c)
        for g, p in zip(tgt, pos, strict=True):
            diffs.append(g - p)
        for f in range(1, N_FRAMES):
            diffs.append(times[f] - t)
        r = array("f", diffs)
        ih = self._inv_half_f
        inv_v = 1.0 / VEL_SCALE_M_S
        frame0 = []
        for a in range(dim):
            frame0.append(r[a] * ih[a])
        for v in vel:
            frame0.append(v * inv_v)
        frame0.append(0.0)
        frame0 += act
        frames = frame0 * N_FRAMES if fresh else frame0 + frames[:(N_FRAMES - 1) * fd]
        age = 2 * dim
        for f in range(1, N_FRAMES):
            frames[f * fd + age] = r[2 * dim + f - 1] * self._inv_period_f
        row = frames
        for a in range(dim):
            row.append(r[dim + a] * ih[a])
        if fresh:
            self._fresh[0] = False
            self._any_fresh = False
        self._one = (row, times)   # _obs and _t take it up when push or reset_envs needs them
        return np.array(row, dtype=np.float32)   # the second rounding, where push multiplies in float32


def _floats(x: np.ndarray | list[float] | tuple[float, ...]) -> list[float]:
    """A 1-D array or sequence as a list of Python floats."""
    return x.reshape(-1).tolist() if isinstance(x, np.ndarray) else [float(v) for v in x]
