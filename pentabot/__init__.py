"""Maglev-Pentabot: levitate and steer a ball magnet under five electromagnets.

Packages, in layers (a package imports only from its own layer or the ones below; the README
draws the diagram and tests/test_layers.py enforces it):

  4  pentabot.cli, pentabot.commands  - the `pentabot` command line
  3  pentabot.sil, pentabot.bench     - software-in-the-loop (demo, simulated rig), benchmarks
  2  pentabot.host, pentabot.training - the rig's runtime; deep-RL training and ONNX export
  1  pentabot.sim, pentabot.firmware  - simulator and envs; firmware build/emulator/simavr tooling
  0  pentabot.protocol, pentabot.model - the wire format; the shared model (scenario, field,
                                         observation, controllers)

`import pentabot` registers the gymnasium ids Pentabot2D-v0, Pentabot3D-v0 and
PentabotTransport-v0 without importing gymnasium itself: the ids are added the moment
gymnasium is imported (or at once, if it already is).
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import sys
from typing import Any

__version__ = "0.1.0"

GYM_IDS = {"Pentabot2D-v0": "2d", "Pentabot3D-v0": "3d", "PentabotTransport-v0": "transport"}


def register_envs() -> None:
    """Register the gymnasium ids (idempotent); the env module itself loads on gymnasium.make."""
    import gymnasium

    for env_id, scenario in GYM_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point="pentabot.sim.envs:PentabotEnv", kwargs={"scenario": scenario})


class _RegisterAfterGymnasium(importlib.abc.MetaPathFinder):
    """Finds nothing itself: wraps gymnasium's loader so the ids register once it has loaded."""

    def find_spec(self, fullname: str, path: Any, target: Any = None) -> importlib.machinery.ModuleSpec | None:
        if fullname != "gymnasium":
            return None
        sys.meta_path.remove(self)
        spec = importlib.machinery.PathFinder.find_spec(fullname, path)
        if spec is None or spec.loader is None:
            return spec
        loader = spec.loader
        exec_module = loader.exec_module

        def exec_then_register(module: Any) -> None:
            exec_module(module)
            register_envs()

        loader.exec_module = exec_then_register  # type: ignore[method-assign]
        return spec


if "gymnasium" in sys.modules:
    register_envs()
elif not any(isinstance(f, _RegisterAfterGymnasium) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterAfterGymnasium())
