"""`pentabot experiments`: the paper's experiments in the simulator, written to a report with figures."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy-2d", default="pentabot2d_ppo", help="2D policy (default the shipped one)")
    parser.add_argument("--policy-3d", default="pentabot3d_sac", help="3D policy (default the shipped one)")
    parser.add_argument(
        "--also-2d", nargs="*", default=[], metavar="POLICY", help="more 2D policies to put beside the main one"
    )
    parser.add_argument(
        "--also-3d", nargs="*", default=[], metavar="POLICY", help="more 3D policies to put beside the main one"
    )
    parser.add_argument(
        "--runs",
        nargs="*",
        default=[],
        metavar="RUN",
        help="training run folders to compare (PPO vs SAC, remap on/off)",
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the target sequences and camera noise (default 0)")
    parser.add_argument("--switches", type=int, default=20, help="target switches per comparison run (default 20)")
    parser.add_argument("--robust-switches", type=int, default=6, help="target switches per robustness run (default 6)")
    parser.add_argument(
        "--sections",
        default="all",
        help="comma-separated: compare-2d, compare-transport, compare-3d, training, robustness-2d, robustness-3d "
        "(default all); sections already in OUT/sections are kept in the report",
    )
    parser.add_argument("--out", default="out/experiments", help="report folder (default out/experiments)")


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
    sections = SECTIONS if args.sections == "all" else tuple(x.strip() for x in args.sections.split(",") if x.strip())
    if p3 is None:
        sections = tuple(x for x in sections if not x.endswith("-3d") or x == "compare-3d")
    report = run_experiments(
        p2,
        p3,
        args.runs,
        args.out,
        seed=args.seed,
        switches=args.switches,
        robust_switches=args.robust_switches,
        sections=sections,
        extra_2d=args.also_2d,
        extra_3d=args.also_3d,
    )
    print(f"wrote {report}")
    return 0
