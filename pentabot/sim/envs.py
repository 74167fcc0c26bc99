"""The gymnasium environments (ids registered in pentabot.sim): one rig per env, the
BatchSim engine with N = 1. Action: float32 Box [-1, 1]^C (one signed drive per coil);
observation: ObservationBuilder's float32 vector; reward per sim/reward.py; terminated on
wall contact (or leaving the workspace without walls), truncated at episode.max_time_s."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from pentabot.sim.batch import BatchSim
from pentabot.model.observation import OBS_ABS_MAX
from pentabot.model.scenario import Scenario, load_scenario


OBS_BOUND = OBS_ABS_MAX


class PentabotEnv(gym.Env):
    """One maglev rig. `scenario`: a name ("2d", "3d", "transport"), a TOML path or a Scenario.

    `remap`: action remapping on/off (None: the scenario's setting); `sigma_p`, `sigma_v_mm_s`:
    reward widths (settable later with set_reward_sigmas); `randomize`: per-episode domain
    randomization, relative std per parameter (see BallPhysics.randomize).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(self, scenario: str | Scenario = "2d", render_mode: str | None = None, remap: bool | None = None,
                 sigma_p: float | None = None, sigma_v_mm_s: float | None = None,
                 randomize: dict[str, float] | None = None):
        self.scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / self.scenario.control_period_s))}
        self.sim = BatchSim(self.scenario, 1, seed=None, remap=remap, sigma_p=sigma_p, sigma_v_mm_s=sigma_v_mm_s,
                            randomize=randomize)
        c = self.scenario.n_coils
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(c,), dtype=np.float32)
        self.observation_space = gym.spaces.Box(-OBS_BOUND, OBS_BOUND, shape=(self.sim.obs_dim,), dtype=np.float32)
        self._seeded = False

    def set_reward_sigmas(self, sigma_p: float, sigma_v_mm_s: float) -> None:
        """Curriculum hook: reward widths (sigma_p relative to the workspace extent, sigma_v in mm/s)."""
        self.sim.set_reward_sigmas(sigma_p, sigma_v_mm_s)

    def _info(self) -> dict[str, Any]:
        sim = self.sim
        return {
            "t_s": float(sim.physics.t_s[0]),
            "pos_m": sim.physics.pos_m[0].astype(float).copy(),
            "vel_m_s": sim.physics.vel_m_s[0].astype(float).copy(),
            "measured_pos_m": sim.camera.pos_m[0].astype(float).copy(),
            "target_m": sim.targets.target_m[0].astype(float).copy(),
            "current_a": sim.physics.current_a[0].astype(float).copy(),
            "contact": bool(sim.physics.contact[0]),
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode (random start near an equilibrium, random target); see BatchSim."""
        super().reset(seed=seed)
        if seed is not None or not self._seeded:
            self.sim.seed(int(self.np_random.integers(2**63 - 1)) if seed is None else seed)
            self._seeded = True
        obs = self.sim.reset()[0]
        return obs, self._info()

    def step(self, action: np.ndarray):
        """One control period; an action with NaN/inf raises InvalidActionError (state unchanged)."""
        obs, rew, term, trunc = self.sim.step(np.asarray(action, dtype=np.float32).reshape(1, -1))
        return obs[0], float(rew[0]), bool(term[0]), bool(trunc[0]), self._info()

    def render(self) -> np.ndarray | None:
        """rgb_array: ball, target and coils (None without a render mode)."""
        if self.render_mode != "rgb_array":
            return None
        from pentabot.sim.render import render_rgb

        sim = self.sim
        return render_rgb(self.scenario, sim.physics.pos_m[0], sim.targets.target_m[0], sim.physics.current_a[0])
