"""pentabot.sim: the simulator (physics, scenarios, sensor model, observation builder,
remapping, reward, envs). Importing it registers the gymnasium ids Pentabot2D-v0,
Pentabot3D-v0 and PentabotTransport-v0 (lazily: the env modules load on gymnasium.make)."""

from __future__ import annotations

GYM_IDS = {"Pentabot2D-v0": "2d", "Pentabot3D-v0": "3d", "PentabotTransport-v0": "transport"}


def _register() -> None:
    import gymnasium

    for env_id, scenario in GYM_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point="pentabot.sim.envs:PentabotEnv", kwargs={"scenario": scenario})


_register()
