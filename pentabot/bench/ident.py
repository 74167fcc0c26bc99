"""`pentabot bench ident`: system identification on seeded synthetic rigs (pentabot.ident.study).

Each rig's hidden parameters are drawn from the robustness bench's ranges (k +-20 % on all
coils and +-10 % per coil, R +-20 %, L +-30 %, ball mass +-20 %, drag x0.6-1.5, latency 0-3
frames, camera noise up to 1 mm); the host's control loop makes an excitation log on it,
`identify` fits it knowing only the nominal scenario, and the estimates are compared with the
truth in the identifiable terms (field gain and net weight per effective mass, L/R, drag per
mass, latency, noise). Then the model-based controller built from the identified file and the
one built from the true parameters each run the control bench on the true rig.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pentabot import cli_args as ca


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default="2d", type=ca.SCENARIO, help="nominal scenario (default 2d)")
    p.add_argument("--rigs", type=ca.integer(1, 1000), default=10, help="number of synthetic rigs (default 10)")
    p.add_argument("--seed", type=ca.SEED, default=0, help="seed of the first rig (default 0)")
    p.add_argument("--duration-s", type=ca.number(5.0, 3600.0, unit="s"), default=30.0,
                   help="length of each excitation log, s (default 30)")
    p.add_argument("--switches", type=ca.integer(1, 100), default=6,
                   help="target switches of the control check (default 6)")
    p.add_argument("--no-control", action="store_true", help="skip the control check")
    p.add_argument("--jobs", type=ca.integer(1, 64), default=1, help="rigs studied in parallel processes (default 1)")
    p.add_argument("--out", default="out/bench/ident", type=ca.output_dir("output folder"),
                   help="folder for the logs (default out/bench/ident)")


def _study(nominal, out: str, duration_s: float, switches: int, control: bool, seed: int):
    """One rig's RigOutcome, or the reason its log was refused (a worker process's job)."""
    from pentabot.errors import UsageError
    from pentabot.ident.study import study_rig

    try:
        return study_rig(nominal, seed, out, duration_s, switches, control)
    except UsageError as exc:
        return str(exc)


def _rig_line(seed: int, o) -> str:
    """One rig's errors (and control check) as a table row."""
    import numpy as np

    e, t = o.errors, o.truth
    line = (f"  {seed:>4}{' '.join(f'{v:+.1%}' for v in e['gain']):>18}{e['gnet'][0]:>+10.1%}"
            f"{' '.join('-' if not np.isfinite(v) else f'{v:+.0%}' for v in e['tau']):>16}"
            f"{o.ident.fit.dynamics.latency_frames:>4}/{t.latency_frames:<3}{e['noise'][0]:>+8.0%}"
            f"{e['drag'][0]:>+8.0%}")
    if o.control:
        (s_t, b_t), (s_i, b_i) = o.control["true"], o.control["identified"]
        line += f"{f'{s_t:.0%} / {b_t:.0%}':>18}{f'{s_i:.0%} / {b_i:.0%}':>14}"
    rs = o.ident.fit.rel_std
    line += "  sigma gain " + " ".join(f"{v:.1%}" for v in rs["gain"]) + f" gnet {rs['gnet'][0]:.1%}"
    line += " tau " + " ".join("-" if not np.isfinite(v) else f"{v:.0%}" for v in rs["tau"])
    line += f" drag {rs['drag'][0]:.1%}"
    return line


def _save(path: Path, scenario: str, outcomes: list, refused: list) -> None:
    """Per rig: the errors and the stated relative stds (for coverage at any interval width)."""
    import json

    rows = [{"seed": o.seed, "errors": {k: [float(x) for x in v] for k, v in o.errors.items()},
             "rel_std": {k: [float(x) for x in v] for k, v in o.ident.fit.rel_std.items()},
             "control": o.control} for o in outcomes]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"scenario": scenario, "rigs": rows,
                                "refused": [{"seed": s, "reason": r} for s, r in refused]}, indent=1))


def run(args: argparse.Namespace) -> int:
    import concurrent.futures
    import contextlib
    import functools

    from tqdm import tqdm

    from pentabot.errors import UsageError
    from pentabot.ident.study import summary_table
    from pentabot.model.scenario import load_scenario

    if args.rigs < 1:
        raise UsageError(f"--rigs must be >= 1, got {args.rigs}")
    nominal = load_scenario(args.scenario)
    outcomes, refused = [], []
    print(f"bench ident: {args.rigs} synthetic rigs around scenario {nominal.name}, "
          f"{args.duration_s:g} s excitation logs")
    head = f"  {'rig':>4}{'gain err':>18}{'gnet err':>10}{'tau err':>16}{'lat':>8}{'noise':>8}{'drag':>8}"
    if not args.no_control:
        head += f"{'model ctl true':>18}{'identified':>14}"
    print(head)
    seeds = range(args.seed, args.seed + args.rigs)
    work = functools.partial(_study, nominal, args.out, args.duration_s, args.switches, not args.no_control)
    with contextlib.ExitStack() as stack:
        if args.jobs > 1:
            pool = stack.enter_context(concurrent.futures.ProcessPoolExecutor(args.jobs))
            results = pool.map(work, seeds)
        else:
            results = map(work, seeds)
        for seed, o in tqdm(zip(seeds, results, strict=True), total=len(seeds), desc="rigs", leave=False):
            if isinstance(o, str):  # a refused log is a result too
                refused.append((seed, o))
                tqdm.write(f"  {seed:>4}  refused: {o}")
                continue
            outcomes.append(o)
            tqdm.write(_rig_line(seed, o))
    _save(Path(args.out) / "results.json", nominal.name, outcomes, refused)
    print("errors over the identified rigs (estimate vs truth; sigma = the stated 1-sigma uncertainty):")
    print(summary_table(outcomes))
    if outcomes and not args.no_control:
        same = sum(o.control["identified"][0] >= o.control["true"][0] for o in outcomes)
        print(f"model-based controller from the identified file: success >= with the true parameters on {same}/"
              f"{len(outcomes)} rigs (success / time in band per rig above)")
    print(f"refused logs: {len(refused)}")
    return 0
