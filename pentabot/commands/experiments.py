"""`pentabot experiments`: the paper's experiments in the simulator, written to a report with figures."""

from __future__ import annotations

import argparse

from pentabot import cli_args as ca


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy-2d", default="pentabot2d_ppo", type=ca.text("--policy-2d", 1000),
                        help="2D policy (default the shipped one)")
    parser.add_argument("--policy-3d", default="pentabot3d_crossq", type=ca.text("--policy-3d", 1000),
                        help="3D policy (default the SAC-family one learned from scratch, as the paper's SAC)")
    parser.add_argument("--also-2d", nargs="*", default=[], type=ca.POLICY, metavar="POLICY",
                        help="more 2D policies to put beside the main one")
    parser.add_argument("--also-3d", nargs="*", default=[], type=ca.POLICY, metavar="POLICY",
                        help="more 3D policies to put beside the main one")
    parser.add_argument("--runs", nargs="*", default=[], type=ca.input_dir("run folder"), metavar="RUN",
                        help="training run folders to compare (PPO vs SAC, remap on/off)")
    parser.add_argument("--seed", type=ca.SEED, default=0,
                        help="seed of the target sequences and camera noise (default 0)")
    parser.add_argument("--switches", type=ca.integer(1, 10000), default=20,
                        help="target switches per comparison run (default 20)")
    parser.add_argument("--robust-switches", type=ca.integer(1, 10000), default=6,
                        help="target switches per robustness run (default 6)")
    parser.add_argument(
        "--sections",
        default="all",
        type=ca.text("--sections", 500),
        help="comma-separated: compare-2d, compare-transport, compare-3d, training, robustness-2d, robustness-3d "
        "(default all); sections already in OUT/sections are kept in the report",
    )
    parser.add_argument("--out", default="out/experiments", type=ca.output_dir("output folder"),
                        help="report folder (default out/experiments)")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pentabot.training.experiments import SECTIONS, run_experiments

    from pentabot.policies import find_shipped

    def _find(spec: str | None) -> str | None:
        if not spec:
            return None
        if Path(spec).is_file():
            return spec
        shipped = find_shipped(spec)
        return str(shipped) if shipped else None

    p2, p3 = _find(args.policy_2d), _find(args.policy_3d)
    for name, given, found in (("2D", args.policy_2d, p2), ("3D", args.policy_3d, p3)):
        if given and not found:
            print(f"note: no {name} policy at {given}; the report compares the baselines only")
    # every policy is loaded once against its rig before any section runs (minutes each):
    # a corrupt or mismatched file is refused now, not after the first sections
    from pentabot.model.controllers.factory import make_controller
    from pentabot.model.scenario import load_scenario

    also_2d = [_find(x) or x for x in args.also_2d]
    also_3d = [_find(x) or x for x in args.also_3d]
    for scn_name, specs in (("2d", [p2, *also_2d]), ("3d", [p3, *also_3d])):
        scn = load_scenario(scn_name)
        for spec in specs:
            if spec is not None:
                make_controller(str(spec), scn)
    sections = SECTIONS if args.sections == "all" else tuple(x.strip() for x in args.sections.split(",") if x.strip())
    if p3 is None:
        sections = tuple(x for x in sections if not x.endswith("-3d") or x == "compare-3d")
    report = run_experiments(p2, p3, args.runs, args.out, seed=args.seed, switches=args.switches,
                             robust_switches=args.robust_switches, sections=sections, extra_2d=also_2d,
                             extra_3d=also_3d)
    print(f"wrote {report}")
    return 0
