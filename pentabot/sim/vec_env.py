"""The batched SB3 VecEnv: N rigs stepped in one numpy call (BatchSim), auto-reset per env with
`terminal_observation` in infos, reward sigmas settable for the curriculum, remap switch."""

from __future__ import annotations

from time import perf_counter
from types import MappingProxyType
from typing import Any
from collections.abc import Iterable, Mapping, Sequence

import gymnasium as gym
import numpy as np
from numpy.typing import DTypeLike
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from pentabot.model.controllers.load_adapt import LoadAdaptSettings
from pentabot.sim.batch import BatchSim
from pentabot.model.observation import OBS_ABS_MAX
from pentabot.model.scenario import Scenario, load_scenario

MAX_RENDERED = 16
# Envs that are not done share one read-only empty info (building thousands of dicts per step
# costs ~5 % of a step); SB3 only reads them. Writing to it raises TypeError instead of leaking.
_NO_INFO: Mapping[str, Any] = MappingProxyType({})
OBS_BOUND = OBS_ABS_MAX


class PentabotVecEnv(VecEnv):
    """N envs of one scenario. `dtype` float32 (default, faster) or float64 for the physics.

    infos: done envs get a dict with "terminal_observation" and "TimeLimit.truncated"
    (truncated and not terminated); the others share one read-only empty mapping. get_attr/set_attr/env_method act
    on this object (every env shares the settings), returning one entry per index.
    """

    def __init__(
        self,
        scenario: str | Scenario = "2d",
        n_envs: int = 64,
        seed: int | None = None,
        remap: bool | None = True,
        sigma_p: float | None = None,
        sigma_v: float | None = None,
        dtype: DTypeLike = np.float32,
        randomize: dict[str, float] | None = None,
        render_mode: str | None = None,
        domain: dict[str, float] | None = None,
        obs_version: int = 1,
        load_adapt: LoadAdaptSettings | None = None,
    ):
        self.scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        self.sim = BatchSim(self.scenario, n_envs, seed=seed, remap=remap, sigma_p=sigma_p, sigma_v_mm_s=sigma_v,
                            dtype=dtype, randomize=randomize, domain=domain, obs_version=obs_version,
                            load_adapt=load_adapt)
        self.render_mode = render_mode
        c = self.scenario.n_coils
        super().__init__(
            n_envs,
            gym.spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(self.sim.obs_dim,), dtype=np.float32),
            gym.spaces.Box(-1.0, 1.0, shape=(c,), dtype=np.float32),
        )
        self._actions: np.ndarray | None = None

    # ---- curriculum / ablation switches ----
    def set_reward_sigmas(self, sigma_p: float, sigma_v: float) -> None:
        """Reward widths: sigma_p relative to the workspace extent, sigma_v in mm/s."""
        self.sim.set_reward_sigmas(sigma_p, sigma_v)

    @property
    def remap(self) -> bool:
        """Action remapping on/off."""
        return self.sim.remap

    @remap.setter
    def remap(self, on: bool) -> None:
        self.sim.remap = bool(on)

    # ---- VecEnv API ----
    def reset(self) -> np.ndarray:
        """Reset all envs (re-seeding first if seed() was called)."""
        if self._seeds[0] is not None:
            self.sim.seed(self._seeds[0])
        self._reset_seeds()
        self._reset_options()
        obs = self.sim.reset()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Store the actions (N, C) for step_wait."""
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        """Step all envs; done envs are reset and their new first observation returned."""
        if self._actions is None:
            raise RuntimeError("step_wait() before step_async(actions)")
        obs, rew, term, trunc = self.sim.step(self._actions)
        t0 = perf_counter() if self.sim.profile is not None else 0.0
        done = term | trunc
        infos: list[Mapping[str, Any]] = [_NO_INFO] * self.num_envs
        if done.any():
            idx = np.flatnonzero(done)
            last = obs[idx]  # one copy; each info gets a row of it
            timeout = trunc[idx] & ~term[idx]
            for j, i in enumerate(idx.tolist()):
                infos[i] = {"terminal_observation": last[j], "TimeLimit.truncated": bool(timeout[j])}
            obs[idx] = self.sim.reset_envs(idx)
        if self.sim.profile is not None:
            self.sim.profile["resets+infos"] = self.sim.profile.get("resets+infos", 0.0) + perf_counter() - t0
        # the shared read-only empty info is a Mapping, not a dict: SB3 only reads infos
        return obs, rew, done, infos  # pyright: ignore[reportReturnType]

    def close(self) -> None:
        """Nothing to release (no subprocesses)."""

    def _indices(self, indices: None | int | Iterable[int]) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        """The attribute of this VecEnv (shared by all envs), once per index."""
        value = getattr(self, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        """Set a shared attribute (applies to all envs)."""
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        """Call a shared method once; its result is returned once per index."""
        result = getattr(self, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices=None) -> list[bool]:
        """No env is wrapped."""
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """rgb_array pictures of the first envs (at most MAX_RENDERED)."""
        from pentabot.sim.render import render_rgb

        sim = self.sim
        return [render_rgb(self.scenario, sim.physics.pos_m[i], sim.targets.target_m[i], sim.physics.current_a[i])
                for i in range(min(self.num_envs, MAX_RENDERED))]
