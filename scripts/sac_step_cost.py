"""What one SAC gradient step and one env step cost in CPU time (one torch thread), for docs/experiments/sac3d.md.

Run: PYTHONPATH=. python scripts/sac_step_cost.py [CONFIG]  (default: training/hyperparams/sac_3d_robust.yaml,
64x64 tanh, batch 256, 16 envs, the robust PPO actor copied in). Prints medians of 5 x 200 steps of CPU time.
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.logger import configure

from pentabot.model.scenario import load_scenario
from pentabot.training import train as T
from pentabot.training.hyperparams import load_hyperparams
from pentabot.training.warm_start import actor_from_onnx, resolve_policy


def _median_cpu_s(fn: Callable[[], Any], reps: int, per: int) -> float:
    out = []
    for _ in range(reps):
        t = time.process_time()
        fn()
        out.append((time.process_time() - t) / per)
    return statistics.median(out)


def main() -> None:
    torch.set_num_threads(1)
    path = sys.argv[1] if len(sys.argv) > 1 else "training/hyperparams/sac_3d_robust.yaml"
    cfg = load_hyperparams(path, "sac")
    p = T._Prepared(load_scenario("3d"), "3d", "sac", cfg, 0, True, 1000, None, None)
    env = T._make_env(p)
    model = T._new_model(p, env, Path(tempfile.mkdtemp()))
    if cfg["init_policy"]:
        actor_from_onnx(model, resolve_policy(cfg["init_policy"]), log_std_init=float(cfg["sac"]["log_std_init"]))
        model.set_reference_from_actor()
    model.set_logger(configure(None, []))
    n_envs = int(cfg["n_envs"])
    state = {"obs": env.reset()}

    def collect(n: int) -> None:
        for _ in range(n):
            action, _ = model.predict(state["obs"], deterministic=False)
            new, rewards, dones, infos = env.step(action)
            model.replay_buffer.add(state["obs"], new, action, rewards, dones, infos)
            state["obs"] = new

    def bare_env(n: int) -> None:
        zero = np.zeros((n_envs, env.action_space.shape[0]), np.float32)
        for _ in range(n):
            env.step(zero)

    def critic_only(n: int) -> None:
        model.actor.requires_grad_(False)
        model._train_critic_only(n, int(cfg["sac"]["batch_size"]))
        model.actor.requires_grad_(True)

    def regularized(n: int) -> None:
        model.release_step = 0
        model._train_regularized(n, int(cfg["sac"]["batch_size"]))

    collect(200)
    print(f"env only, {n_envs} envs: {n_envs / _median_cpu_s(lambda: bare_env(100), 5, 100):,.0f} env steps/CPU-s")
    rate = n_envs / _median_cpu_s(lambda: collect(100), 5, 100)
    print(f"env + actor forward + replay add: {rate:,.0f} env steps/CPU-s")
    batch = int(cfg["sac"]["batch_size"])
    rows = [("critic-only gradient step", lambda: critic_only(200))]
    rows.append(("SB3 SAC gradient step", lambda: super(type(model), model).train(200, batch)))
    if model.uses_reference:
        rows.append(("BC-regularised SAC gradient step", lambda: regularized(200)))
    for name, fn in rows:
        cost = _median_cpu_s(fn, 5, 200)
        print(f"{name}: {cost * 1e3:.2f} ms ({1 / cost:.0f} / CPU-s)")
    env.close()


if __name__ == "__main__":
    main()
