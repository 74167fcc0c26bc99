"""`pentabot bench env`: simulator throughput in env-steps/s, a single gymnasium env and the
batched VecEnv at several N, 2D and 3D; medians over repeats, and where the time goes."""

from __future__ import annotations

import argparse

from pentabot import cli_args as ca
import time


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of `pentabot bench env` (cheap: no numpy import here)."""
    p.add_argument("--scenario", nargs="+", default=["2d", "3d"], type=ca.SCENARIO, help="scenarios (default: 2d 3d)")
    p.add_argument("--n", nargs="+", type=ca.integer(1, 65536), default=[1, 64, 1024, 4096],
                   help="batch sizes (default: 1 64 1024 4096)")
    p.add_argument("--repeats", type=ca.integer(1, 1000), default=3,
                   help="timed repeats per case; the median is reported")
    p.add_argument("--env-steps", type=ca.integer(1, 10**9), default=40000,
                   help="env-steps per repeat (20 to 500 batched steps)")
    p.add_argument("--dtype", choices=["float32", "float64"], default="float32", help="VecEnv physics dtype")
    p.add_argument("--action-noise", type=ca.number(0, 10), default=0.05,
                   help="std of the noise on the hold action; more noise, shorter episodes, more resets")
    p.add_argument("--seed", type=ca.SEED, default=0)
    p.add_argument("--field", choices=("scenario", "dipole", "finite", "both"), default="scenario",
                   help="coil field model: the scenario's (default), dipole, finite, or both one after the other")


def _scenario(spec: str):
    """'2d', a path, or 'NAME@finite' / 'NAME@dipole' (the field model overridden)."""
    from pentabot.model.scenario import load_scenario

    name, _, model = spec.partition("@")
    scn = load_scenario(name)
    return scn.with_overrides(field_model__model=model) if model else scn


def _policy_actions(sim, rng, count: int, noise: float):
    """The reset's hold action plus noise: the ball lingers, then falls away (unstable), so
    episodes end and auto-resets are part of the figure, as early in training."""
    import numpy as np

    base = sim.prev_action.copy()
    return [np.clip(base + rng.normal(0.0, noise, base.shape), -1, 1).astype(np.float32) for _ in range(count)]


def _time_vec(scenario: str, n: int, steps: int, repeats: int, dtype, seed: int, noise: float
              ) -> tuple[float, float, dict[str, float], float]:
    import numpy as np

    from pentabot.sim.vec_env import PentabotVecEnv

    env = PentabotVecEnv(_scenario(scenario), n, seed=seed, dtype=dtype)
    env.reset()
    acts = _policy_actions(env.sim, np.random.default_rng(seed), 8, noise)
    for k in range(3):
        env.step(acts[k % 8])
    calls = min(max(20, steps // n), 500)
    rates, cpu_rates, dones = [], [], 0
    env.sim.profile = {}
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        for k in range(calls):
            dones += int(env.step(acts[k % 8])[2].sum())
        rates.append(n * calls / (time.perf_counter() - t0))
        cpu_rates.append(n * calls / max(time.process_time() - c0, 1e-9))
    share = dict(env.sim.profile)
    return float(np.median(rates)), float(np.median(cpu_rates)), share, dones / (repeats * calls)


def _time_single(scenario: str, steps: int, repeats: int, seed: int, noise: float) -> tuple[float, float]:
    import numpy as np

    from pentabot.sim.envs import PentabotEnv

    env = PentabotEnv(_scenario(scenario))
    env.reset(seed=seed)
    acts = _policy_actions(env.sim, np.random.default_rng(seed), 8, noise)
    rates, cpu_rates = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        for k in range(steps):
            _, _, term, trunc, _ = env.step(acts[k % 8][0])
            if term or trunc:
                env.reset()
        rates.append(steps / (time.perf_counter() - t0))
        cpu_rates.append(steps / max(time.process_time() - c0, 1e-9))
    return float(np.median(rates)), float(np.median(cpu_rates))


def run(args: argparse.Namespace) -> int:
    """Print the throughput table and the per-stage time shares."""
    import numpy as np

    from pentabot.errors import UsageError

    if args.repeats < 1 or args.env_steps < 1 or any(n < 1 for n in args.n):
        raise UsageError("--repeats, --env-steps and every --n must be >= 1")
    if not 0.0 <= args.action_noise <= 2.0:
        raise UsageError(f"--action-noise must be in [0, 2], got {args.action_noise}")
    dtype = np.float32 if args.dtype == "float32" else np.float64
    import os

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"env throughput: median of {args.repeats} repeats, actions = hold action + N(0, {args.action_noise:g}); "
          f"VecEnv physics in {args.dtype}; auto-resets included; {os.cpu_count()} CPUs, load {load:.1f}")
    print("(per CPU-s = env-steps per second of this process's CPU time: the figure to trust on a busy machine)")
    print(
        f"{'scenario':<10}{'env':<18}{'N':>6}{'env-steps/s':>14}{'per CPU-s':>14}{'vs single':>11}{'resets/step':>13}"
    )
    shares: list[tuple[str, int, dict[str, float]]] = []
    models = {"scenario": [""], "dipole": ["@dipole"], "finite": ["@finite"], "both": ["@dipole", "@finite"]}
    for scen in [s + m for s in args.scenario for m in models[args.field]]:
        single_steps = max(200, min(args.env_steps // 20, 1000))
        single, single_cpu = _time_single(scen, single_steps, args.repeats, args.seed, args.action_noise)
        print(f"{scen:<10}{'gym (1 env)':<18}{1:>6}{single:>14,.0f}{single_cpu:>14,.0f}{1.0:>10.1f}x{'':>13}")
        for n in args.n:
            rate, cpu_rate, share, resets = _time_vec(scen, n, args.env_steps, args.repeats, dtype, args.seed,
                                                        args.action_noise)
            print(f"{scen:<10}{'PentabotVecEnv':<18}{n:>6}{rate:>14,.0f}{cpu_rate:>14,.0f}"
                  f"{rate / single:>10.1f}x{resets:>13.2f}")
            shares.append((scen, n, share))
    print("\nwhere the time goes (share of VecEnv step time):")
    stages = ["action+remap", "physics", "camera", "targets+reward+done", "observation", "resets+infos"]
    print(f"{'scenario':<10}{'N':>6}  " + "".join(f"{s:>21}" for s in stages))
    for scen, n, share in shares:
        total = sum(share.values()) or 1.0
        print(f"{scen:<10}{n:>6}  " + "".join(f"{100 * share.get(s, 0.0) / total:>20.1f}%" for s in stages))
    return 0
