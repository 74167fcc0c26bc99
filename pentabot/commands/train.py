"""`pentabot train`: train a policy (PPO 2D, SAC 3D; TQC and CrossQ from sb3-contrib) with the three-phase
curriculum into a run folder,
or fine-tune a run (`--from`) on another scenario, e.g. an identified rig."""

from __future__ import annotations

import argparse

from pentabot import cli_args as ca


STEPS = ca.integer(1, 10**10, unit="env steps")  # accepts 5e6, 5000000 or 5_000_000


def _file_algo(path: str) -> str | None:
    """The `algo` a hyperparameter file names (checked in full by load_hyperparams), or None."""
    from pentabot.config import load_file
    from pentabot.training.hyperparams import ALGOS

    algo = load_file(path).get("algo")
    return algo.lower() if isinstance(algo, str) and algo.lower() in ALGOS else None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default=None, type=ca.SCENARIO,
                        help="2d, 3d, transport or a scenario TOML path (default 2d)")
    parser.add_argument("--algo", default=None, type=str.lower, choices=("ppo", "sac", "tqc", "crossq"),
                        help="ppo, sac, tqc or crossq (default: the --config file's algo; else ppo for 2D, sac for 3D)")
    parser.add_argument("--config", default=None, type=ca.input_file("--config", text=True),
                        help="hyperparameter YAML (default training/hyperparams/<algo>_<scenario>.yaml; with "
                        "--from: the fine-tune's, e.g. a smaller step size, with RUN's network shapes)")
    parser.add_argument(
        "--steps-per-phase", type=STEPS, default=5_000_000,
        help="env steps per curriculum phase, 3 phases (default 5e6, the paper's)",
    )
    parser.add_argument("--seed", type=ca.SEED, default=0,
                        help="seed of the envs, the networks and the sampling (default 0)")
    parser.add_argument("--no-remap", action="store_true", help="turn action remapping off (the ablation)")
    parser.add_argument("--runs-dir", default="runs", type=ca.output_dir("--runs-dir"),
                        help="where run folders are made (default runs/)")
    parser.add_argument("--name", default=None, type=ca.text("--name", 100, r"[A-Za-z0-9._+-]+"),
                        help="run folder suffix (default a timestamp)")
    parser.add_argument("--resume", metavar="RUN", default=None, type=ca.input_dir("--resume run folder"),
                        help="continue RUN from its latest checkpoint with its own settings")
    parser.add_argument(
        "--from",
        dest="from_run",
        metavar="RUN",
        default=None,
        type=ca.text("--from", 1000),
        help="fine-tune: start a new run from RUN (a run folder, its best|final|latest subfolder, a run archive .zip, "
        "or a shipped run checkpoint such as pentabot2d_robust) on --scenario (e.g. the rig.toml `pentabot identify` "
        "wrote), with RUN's hyperparameters and randomization (or --config's), now centred on that scenario; trains "
        "--steps env steps in the curriculum's last phase; an off-policy run's replay buffer comes along",
    )
    parser.add_argument(
        "--steps",
        type=STEPS,
        default=1_000_000,
        help="env steps of a --from fine-tune (default 1e6: minutes on 2 cores)",
    )
    parser.add_argument("--n-envs", type=ca.integer(1, 4096), default=None, help="override the number of parallel envs")
    parser.add_argument("--eval-every", type=STEPS, default=None, help="override env steps between bench evaluations")
    parser.add_argument("--threads", type=ca.integer(1, 1024), default=None, help="override torch threads")
    parser.add_argument(
        "--max-wall-min",
        type=ca.number(0.0, 1e6, lo_open=True),
        default=None,
        help="wall-clock budget in minutes: training stops there with its final evaluation, model and summary "
        "(default: the step budget only)",
    )
    parser.add_argument(
        "--max-cpu-min",
        type=ca.number(0.0, 1e6, lo_open=True),
        default=None,
        help="CPU-time budget in minutes (this process, all threads): like --max-wall-min, but a machine "
        "busy with other work does not shrink it (runs compared on one budget get the same computation)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar (for logs)")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="print curriculum switches and evaluations")


def _optional_flags(args: argparse.Namespace, *first: tuple[str, object]) -> list[str]:
    """The optional flags given (after any `first` ones), then --runs-dir if not the default."""
    argv: list[str] = []
    for flag, value in (*first, ("--n-envs", args.n_envs), ("--eval-every", args.eval_every),
                        ("--threads", args.threads), ("--name", args.name),
                        ("--max-wall-min", getattr(args, "max_wall_min", None)),
                        ("--max-cpu-min", getattr(args, "max_cpu_min", None))):
        if value is not None:
            argv += [flag, str(value)]
    if args.runs_dir != "runs":
        argv += ["--runs-dir", str(args.runs_dir)]
    return argv


def _command_line(args: argparse.Namespace, algo: str | None) -> list[str]:
    """The canonical `pentabot train` command line of these arguments (recorded in the run folder)."""
    if args.resume:
        return ["pentabot", "train", "--resume", str(args.resume)]
    if args.from_run:
        argv = [
            "pentabot",
            "train",
            "--scenario",
            str(args.scenario),
            "--from",
            str(args.from_run),
            "--steps",
            str(args.steps),
        ]
        return argv + _optional_flags(args, ("--config", args.config)) + ["--seed", str(args.seed)]
    argv = ["pentabot", "train", "--scenario", str(args.scenario), "--algo", str(algo)]
    argv += ["--steps-per-phase", str(args.steps_per_phase), "--seed", str(args.seed)]
    argv += _optional_flags(args, ("--config", args.config))
    if args.no_remap:
        argv.append("--no-remap")
    return argv


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pentabot.extras import TRAIN_MODULES, require
    from pentabot.model.scenario import load_scenario

    # bad input files are refused before torch is even imported (seconds)
    if args.scenario:
        load_scenario(args.scenario)
    if args.config:
        from pentabot.training.hyperparams import load_hyperparams

        if args.algo is None:
            args.algo = _file_algo(args.config)
        sc = str(args.scenario or "2d").lower()
        load_hyperparams(args.config, (args.algo or ("sac" if sc.startswith("3d") else "ppo")).lower())
    require("train", TRAIN_MODULES, "pentabot train")
    from pentabot.training.train import TrainOptions, train

    from pentabot.errors import UsageError

    if args.resume:
        given = [
            flag
            for flag, value in (
                ("--scenario", args.scenario),
                ("--algo", args.algo),
                ("--config", args.config),
                ("--n-envs", args.n_envs),
                ("--eval-every", args.eval_every),
                ("--threads", args.threads),
                ("--name", args.name),
            )
            if value is not None
        ]
        given += ["--no-remap"] if args.no_remap else []
        given += ["--steps-per-phase"] if args.steps_per_phase != 5_000_000 else []
        given += ["--from"] if args.from_run else []
        if given:
            raise UsageError(f"--resume continues a run with its own saved settings; drop {', '.join(given)}")
    if args.from_run:
        given = ["--algo"] if args.algo is not None and not args.config else []
        given += ["--no-remap"] if args.no_remap else []
        given += ["--steps-per-phase"] if args.steps_per_phase != 5_000_000 else []
        if given:
            raise UsageError(
                f"--from keeps the source run's algorithm and action remapping; drop {', '.join(given)} "
                "(budget: --steps; other hyperparameters: --config)"
            )
    elif args.steps != 1_000_000:
        raise UsageError("--steps is the budget of a --from fine-tune; a new run uses --steps-per-phase")
    if args.from_run and args.scenario is None:
        raise UsageError(
            "--from needs --scenario: the scenario to fine-tune on (e.g. the rig.toml `pentabot identify` wrote)"
        )
    args.scenario = args.scenario or "2d"
    algo = args.algo
    if algo is None and not args.resume:
        algo = "sac" if str(args.scenario).lower().startswith("3d") else "ppo"
    opts = TrainOptions(
        scenario=args.scenario,
        algo=(algo or "ppo").lower(),
        config=args.config,
        steps_per_phase=args.steps_per_phase,
        seed=args.seed,
        remap=not args.no_remap,
        runs_dir=Path(args.runs_dir),
        name=args.name,
        resume=args.resume,
        from_run=args.from_run,
        finetune_steps=args.steps,
        max_wall_s=None if args.max_wall_min is None else float(args.max_wall_min) * 60.0,
        max_cpu_s=None if args.max_cpu_min is None else float(args.max_cpu_min) * 60.0,
        n_envs=args.n_envs,
        eval_every=args.eval_every,
        torch_threads=args.threads,
        progress=not args.no_progress,
        verbose=args.verbose,
        argv=_command_line(args, algo),
    )
    res = train(opts)
    print(f"run: {res.run.path}")
    print(
        f"steps: {res.total_steps}  wall: {res.wall_s:.1f} s  speed: {res.env_steps_per_s:,.0f} env steps/s  best "
        f"score: {res.best_score:.4f}"
    )
    print(f"export: pentabot export {res.run.path} --out <name>.onnx")
    return 0
