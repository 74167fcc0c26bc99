"""Maglev-Pentabot: levitate and steer a ball magnet under five electromagnets.

Subpackages (one per top-level folder of the repository):
  pentabot.protocol  - the versioned binary protocol (spec, generated codec)
  pentabot.sim       - physics, scenarios, gymnasium environments, baselines, benchmarks
  pentabot.training  - deep-RL training, curriculum, ONNX export
  pentabot.host      - serial link, vision, state estimation, the control loop
"""

__version__ = "0.1.0"
