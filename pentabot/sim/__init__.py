"""pentabot.sim: the simulator: rigid-ball physics with R-L coils and oil, the camera model,
reward, the gymnasium envs and the batched VecEnv, the closed-loop runner, the
controllable-region analysis and the scaling law. The model it simulates (scenario, field,
observation, controllers) is pentabot.model."""

from pentabot import GYM_IDS, register_envs

__all__ = ["GYM_IDS", "register_envs"]
