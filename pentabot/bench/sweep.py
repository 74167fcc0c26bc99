"""`pentabot bench sweep`: what running trials through `pentabot sweep` (Ray) costs over calling the trial
code (train + export + bench) directly in this process, per trial, on one machine."""

from __future__ import annotations

import argparse
import time

from pentabot import cli_args as ca

SWEEP_FILE = """\
name = "bench-sweep"
base = "ppo_2d.yaml"
seeds = {seeds}
steps_per_phase = {steps}
[overrides]
n_envs = 8
checkpoint_every_steps = {steps}
"ppo.n_steps" = 64
"ppo.batch_size" = 256
"ppo.n_epochs" = 2
eval = {{every_steps = {steps}, n_targets = 2, dwell_s = 0.5}}
[bench]
switches = 2
dwell_s = 1.0
[early_stop]
patience = 100
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--trials", type=ca.integer(1, 100), default=4, help="trials (seeds) of the tiny sweep (default 4)")
    p.add_argument("--steps-per-phase", type=ca.integer(100, 10**7), default=2000,
                   help="env steps per curriculum phase of each trial (default 2000)")
    p.add_argument("--workers", type=ca.integer(1, 256), default=1,
                   help="trials at a time in the sweep (default 1: the same serial work as the direct calls)")
    p.add_argument("--out", default=None, type=ca.output_dir("--out"), help="folder for the runs (default a temp one)")


def run(args: argparse.Namespace) -> int:
    import statistics
    import tempfile
    from pathlib import Path

    from pentabot.extras import TRAIN_MODULES, require

    require("train", TRAIN_MODULES, "pentabot bench sweep")
    require("sweep", ("ray",), "pentabot bench sweep")
    import ray

    from pentabot.sweep.config import load_sweep
    from pentabot.sweep.runner import _write_configs, run_sweep, start_ray, trial_spec
    from pentabot.sweep.trial import run_trial

    root = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    root.mkdir(parents=True, exist_ok=True)
    cfg = root / "bench_sweep.toml"
    cfg.write_text(SWEEP_FILE.format(seeds=list(range(args.trials)), steps=args.steps_per_phase), encoding="utf-8")
    sweep = load_sweep(cfg)

    # direct: the trial code in this process, one after the other (what a shell loop of `pentabot train` does,
    # without its per-process start-up)
    direct_out = root / "direct"
    _write_configs(sweep, direct_out)
    direct: list[float] = []
    t0 = time.perf_counter()
    for trial in sweep.trials:
        t = time.perf_counter()
        run_trial(trial_spec(sweep, trial, direct_out))
        direct.append(time.perf_counter() - t)
    direct_total = time.perf_counter() - t0

    t = time.perf_counter()
    start_ray(None, max(args.workers, 1))
    ray_start = time.perf_counter() - t
    try:
        t = time.perf_counter()
        with open(root / "sweep.log", "w", encoding="utf-8") as log:
            outcome = run_sweep(sweep, root / "sweep", max_concurrent=args.workers, stream=log)
        sweep_total = time.perf_counter() - t
    finally:
        ray.shutdown()
    inside = [float(r["trial_wall_s"]) for r in outcome.records]
    n = len(sweep.trials)
    print(f"bench sweep: {n} tiny PPO 2D trials of {3 * args.steps_per_phase:,} env steps (+ export + a 2-switch "
          f"bench), sweep with {args.workers} worker(s); runs in {root}")
    print(f"  {'':<44}{'median s':>10}{'total s':>10}")
    print(f"  {'direct run_trial() per trial':<44}{statistics.median(direct):>10.2f}{direct_total:>10.1f}")
    print(f"  {'sweep: trial wall inside its Ray worker':<44}{statistics.median(inside):>10.2f}{sum(inside):>10.1f}")
    print(f"  {'sweep: whole run_sweep (table, figure incl.)':<44}{sweep_total / n:>10.2f}{sweep_total:>10.1f}")
    print(f"  {'local Ray start-up (once per sweep)':<44}{'':>10}{ray_start:>10.1f}")
    over = (sweep_total - direct_total * (1.0 if args.workers == 1 else 1.0 / args.workers)) / n
    print(f"overhead per trial (sweep wall - direct wall{'' if args.workers == 1 else ' / workers'}) / trials: "
          f"{over:+.2f} s; plus {ray_start:.1f} s of Ray start-up per sweep")
    return 0
