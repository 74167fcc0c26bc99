"""The three-phase reward curriculum of SPEC section 5: reward widths (sigma_p, sigma_v) narrow as training goes on.

r = alpha * exp(-e_p^2 / (2 sigma_p^2) - v^2 / (2 sigma_v^2)); the numbers are the paper's, in the
units the environment documents for `PentabotVecEnv.set_reward_sigmas` (see pentabot.sim.vec_env).
"""

from __future__ import annotations

from typing import Any

from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

# (sigma_p, sigma_v) per phase, the paper's three phases.
PAPER_PHASES: tuple[tuple[float, float], ...] = ((0.15, 50.0), (0.10, 30.0), (0.05, 10.0))
PAPER_STEPS_PER_PHASE = 5_000_000


def phase_at(step: int, steps_per_phase: int, n_phases: int = len(PAPER_PHASES)) -> int:
    """Index of the phase that env step `step` falls in (the last phase continues past the end)."""
    if steps_per_phase <= 0:
        raise ValueError("steps_per_phase must be positive")
    return min(max(int(step), 0) // int(steps_per_phase), n_phases - 1)


def base_env(env: VecEnv) -> VecEnv:
    """The innermost VecEnv under wrappers such as VecNormalize or VecMonitor."""
    while isinstance(env, VecEnvWrapper):
        env = env.venv
    return env


class CurriculumCallback(BaseCallback):
    """Sets the env's reward sigmas for the phase the run is in; switches at phase boundaries.

    Works after a resume too: the phase follows from the model's num_timesteps.
    """

    def __init__(
        self,
        steps_per_phase: int,
        phases: tuple[tuple[float, float], ...] = PAPER_PHASES,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        self.steps_per_phase = int(steps_per_phase)
        self.phases = tuple(phases)
        self.phase = -1

    def _apply(self) -> None:
        phase = phase_at(self.num_timesteps, self.steps_per_phase, len(self.phases))
        if phase != self.phase:
            sigma_p, sigma_v = self.phases[phase]
            base_env(self.training_env).set_reward_sigmas(sigma_p, sigma_v)  # type: ignore[attr-defined]
            self.phase = phase
            if self.verbose:
                print(
                    f"curriculum: phase {phase + 1}/{len(self.phases)} sigma_p={sigma_p} sigma_v={sigma_v} at step "
                    f"{self.num_timesteps}"
                )
        self.logger.record("curriculum/phase", self.phase + 1)
        self.logger.record("curriculum/sigma_p", self.phases[self.phase][0])
        self.logger.record("curriculum/sigma_v", self.phases[self.phase][1])

    def _on_training_start(self) -> None:
        self._apply()

    def _on_rollout_start(self) -> None:
        # PPO learns from whole rollouts: switch only between them so one rollout has one reward.
        self._apply()

    def _on_step(self) -> bool:
        if self.model is not None and not _is_on_policy(self.model):
            self._apply()
        return True


def _is_on_policy(model: Any) -> bool:
    from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

    return isinstance(model, OnPolicyAlgorithm)
