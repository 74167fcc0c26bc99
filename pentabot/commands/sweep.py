"""`pentabot sweep CONFIG`: many training runs (seeds x hyperparameters x randomization ranges) on Ray,
each an ordinary run folder, summarized in one table with 95 % intervals over seeds and a figure."""

from __future__ import annotations

import argparse

from pentabot import cli_args as ca

EXAMPLE = """\
example: does action remapping matter in 2D? (a shorter training/sweeps/compare_2d.toml)

  base = "ppo_2d.yaml"              # a training/hyperparams file, as `pentabot train --config` takes
  seeds = [0, 1, 2, 3, 4]
  steps_per_phase = 200000          # x 3 curriculum phases per trial
  [overrides]                       # dotted hyperparameter keys, checked against the schema
  n_envs = 64
  "eval.every_steps" = 100000
  [[variants]]
  label = "remap on"
  [[variants]]
  label = "remap off"
  remap = false
  # [[variants]]                    # another algorithm, its own budget (training/sweeps/compare_3d.toml)
  # label = "SAC"
  # base = "sac_3d.yaml"
  # max_wall_min = 4                # minutes of training per trial (also a top-level key)
  [grid]                            # optional: every combination, crossed with the variants
  # "ppo.learning_rate" = [3e-4, 1e-3]
  [random]                          # optional: random draws from ranges (randomization ranges too)
  # samples = 4
  # ranges = {"randomize.mass" = [0.0, 0.3], "ppo.learning_rate" = {log = [1e-4, 1e-3]}}
  [bench]                           # each trial's best model, exported to ONNX, on `bench control`
  seeds = [0, 1]
  baselines = ["pid", "model"]
  [early_stop]                      # on the training-time evaluation score
  grace_steps = 200000
  median = true
  patience = 4

  pentabot sweep training/sweeps/compare_2d.toml --dry-run   # list the trials, check the file
  nice -n 19 pentabot sweep training/sweeps/compare_2d.toml --max-concurrent 1
  pentabot sweep training/sweeps/compare_2d.toml --address ray://head:10001   # on a Ray cluster

Each trial is a run folder OUT/runs/<scenario>-<algo>-<configuration>-<hash>-s<seed>/ trained by
the same code as `pentabot train` (OUT/configs/*.yaml are the --config files; each run's
command.txt has the equivalent `pentabot train` line). The table (OUT/table.md, OUT/table.csv)
gives every bench metric as mean [95 % Student t-interval] over the seeds; OUT/figure.png plots
them with the training curves. Interrupted (Ctrl-C, kill -9, a reboot)? Run the same command
again: finished trials are kept, unfinished ones continue from their run's latest checkpoint
(checkpoint_every_steps) or start again if they had none. Adding seeds or values to the file and
rerunning trains only the new trials.
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.epilog = EXAMPLE
    parser.add_argument("config", metavar="CONFIG", type=ca.input_file("sweep file", text=True),
                        help="sweep file (.toml or .yaml), e.g. training/sweeps/compare_2d.toml")
    parser.add_argument("--out", default=None, type=ca.output_dir("--out"),
                        help="sweep folder (default runs/sweeps/<sweep name>)")
    parser.add_argument("--address", default=None, type=ca.text("--address", 500),
                        help="join this Ray cluster (e.g. auto, ray://head:10001) instead of a local Ray")
    parser.add_argument("--num-cpus", type=ca.integer(1, 4096), default=None,
                        help="CPUs of the local Ray (default: this machine's cores)")
    parser.add_argument("--max-concurrent", type=ca.integer(1, 4096), default=None,
                        help="trials at a time (default: the file's max_concurrent, else CPUs / cpus_per_trial)")
    parser.add_argument("--report", metavar="DIR", default=None, type=ca.output_dir("--report"),
                        help="also put the table and figure into the experiments report in DIR "
                        "(e.g. docs/experiments: DIR/sections/sweep-<name>.md, then DIR/report.md reassembled)")
    parser.add_argument("--table-only", action="store_true",
                        help="run nothing: write the table and figure of the trials finished so far (also while "
                        "the sweep runs elsewhere)")
    parser.add_argument("--dry-run", action="store_true",
                        help="check the file, list the configurations and trials (finished ones marked), run nothing")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pentabot.errors import UsageError
    from pentabot.sweep.config import load_sweep

    sweep = load_sweep(args.config)  # a bad file is one line naming the key, before Ray or torch start
    out = Path(args.out) if args.out else Path("runs") / "sweeps" / sweep.name
    if args.address and args.num_cpus:
        raise UsageError("--num-cpus sizes a local Ray; a cluster given with --address keeps its own size")
    if args.dry_run:
        from pentabot.sweep.trial import read_trial

        print(f"sweep {sweep.name}: {' and '.join(sweep.algos)} on {sweep.scenario}, {sweep.budget} per "
              f"trial, seeds {sweep.seeds}, folder {out}")
        for conf in sweep.configurations:
            print(f"  {conf.label}: {conf.settings or 'the base file'} ({conf.algo}, {conf.budget}, remap "
                  f"{'on' if conf.remap else 'off'}, base {conf.base})")
        for trial in sweep.trials:
            rec = read_trial(sweep.run_dir(out, trial))
            print(f"    {trial.name}: {rec['status'] if rec else 'to run'}")
        return 0
    from pentabot.extras import TRAIN_MODULES, require

    if not args.table_only:
        require("train", TRAIN_MODULES, "pentabot sweep")
        require("sweep", ("ray",), "pentabot sweep")
    from pentabot.sweep.runner import run_sweep

    outcome = run_sweep(sweep, out, address=args.address, num_cpus=args.num_cpus, max_concurrent=args.max_concurrent,
                        table_only=args.table_only)
    print((out / "table.md").read_text(encoding="utf-8"))
    print(f"{outcome.ran} trial(s) run, {outcome.kept} finished before, in {outcome.wall_s:.0f} s; "
          f"table {out / 'table.md'}, figure {out / 'figure.png'}")
    if args.report:
        from pentabot.sweep.report import write_report_section

        command = f"pentabot sweep {args.config}" + (f" --out {args.out}" if args.out else "")
        print(f"wrote {write_report_section(sweep, out, Path(args.report), command)}")
    if outcome.failed:
        print(f"failed: {', '.join(outcome.failed)} (see {out / 'failed'}/); rerun the command to retry them")
        return 1
    return 0
