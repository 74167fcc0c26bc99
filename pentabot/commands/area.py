"""`pentabot area`: the controllable-region analysis (paper Fig. 3): regions, figures, CSV,
the paper's two findings as PASS/FAIL lines, and the open-loop (Earnshaw) instability."""

from __future__ import annotations

import argparse

from pentabot import cli_args as ca
from pathlib import Path

from pentabot.errors import UsageError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options: scenarios, output folder, current limits, grid resolution, quick mode."""
    parser.add_argument("--scenario", default="2d,3d", type=ca.SCENARIO_LIST,
                        help="2d, 3d, a scenario .toml file, or a comma-separated list (default: 2d,3d)")
    parser.add_argument("--out", default="out/area", type=ca.output_dir("output folder"),
                        help="output folder for figures and CSV (default out/area)")
    parser.add_argument("--limits", default="0.5,1,2", type=ca.text("--limits", 200),
                        help="current limits in A, comma-separated (default 0.5,1,2)")
    parser.add_argument("--resolution-mm", type=ca.number(0.1, 100, unit="mm"), default=None,
                        help="grid step in mm (default: 5 for 2D and the 3D slices, 10 for the 3D volume; "
                             "a 5 mm 3D volume takes several minutes)")
    parser.add_argument("--quick", action="store_true", help="coarse grids (tests, a first look)")
    parser.add_argument("--weight", choices=("paper", "net"), default="paper",
                        help="what the currents balance: paper = M g, as the paper's analysis (default); "
                             "net = gravity minus the fluid's buoyancy, what the simulator and a rig in oil hold")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def parse_limits(text: str) -> list[float]:
    """'0.5,1,2' -> [0.5, 1.0, 2.0], with a clear error on anything else."""
    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise UsageError(f"--limits must be comma-separated numbers in A, e.g. 0.5,1,2; got {text!r}") from None
    if not vals or any(not (v > 0 and v < float("inf")) for v in vals):
        raise UsageError(f"--limits must be positive current limits in A, got {text!r}")
    return sorted(set(vals))


def _fmt_unit(dim: int) -> tuple[str, float]:
    return ("cm^2", 1e4) if dim == 2 else ("cm^3", 1e6)


def report(an) -> list[str]:
    """The printed lines of one scenario's analysis."""
    import numpy as np

    sc = an.scenario
    unit, scale = _fmt_unit(sc.dim)
    what = "area" if sc.dim == 2 else "volume"
    weight_text = "M g, the paper" if an.weight == "paper" else "net of buoyancy in " + sc.fluid.medium
    lines = [f"== scenario {sc.name} ({sc.dim}D, {sc.n_coils} coils), grid {an.resolution_m * 1e3:g} mm, "
             f"weight balanced {sc.net_weight_n * 1e3:.3f} mN ({weight_text}; "
             f"--weight {'net' if an.weight == 'paper' else 'paper'} for the other); "
             "keep-out: radius + ball + coil body; "
             f"near-null-field holds rejected"]
    header = f"  {'polarity':<10} " + " ".join(f"{f'|I|<={lim:g} A':>12}" for lim in an.maps[0].limits_a)
    lines.append(f"  reachable {what} ({unit}), method: {an.maps[0].method}")
    lines.append(header)
    for mp in an.maps:
        lines.append(
            f"  {mp.polarity_name:<10} " + " ".join(f"{mp.size(i) * scale:>12.4g}" for i in range(len(mp.limits_a)))
        )
    if an.slices:
        for plane, maps in an.slices.items():
            for mp in maps:
                lines.append(f"  slice {plane} {mp.polarity_name:<10} (cm^2) "
                             + " ".join(f"{mp.size(i) * 1e4:>9.4g}" for i in range(len(mp.limits_a))))
    for claim, ok, nums in an.findings():
        if sc.dim == 2:
            lines.append(f"  {'PASS' if ok else 'FAIL'}: paper finding: {claim}: {nums}")
        else:  # the paper states its findings for the 2D analysis
            lines.append(f"  3D check ({'holds' if ok else 'does not hold'}): {claim}: {nums}")
    lim = an.maps[0].limits_a[-1]
    for name, e in an.earnshaw.items():
        if e.n == 0:
            lines.append(f"  Earnshaw ({name}, {lim:g} A): no equilibria found")
            continue
        extra = f", {e.unstable_fraction_3d * 100:.1f} % with the out-of-plane axis" if sc.dim == 2 else ""
        lines.append(
            f"  Earnshaw ({name}, {lim:g} A, {e.n} equilibria): {e.unstable_fraction * 100:.1f} % unstable "
            f"in open loop{extra}; max eigenvalue of dF/dr {e.max_eigenvalue_n_m:.3g} N/m (median "
            f"{e.median_max_eigenvalue_n_m:.3g}); growth rate sqrt(lambda/m_eff) max {e.max_growth_rate_1_s:.3g} 1/s, "
            f"median {e.median_growth_rate_1_s:.3g} 1/s (e-folding "
            f"{1e3 / max(e.median_growth_rate_1_s, 1e-30):.3g} ms; "
            f"{e.median_growth_rate_drag_1_s:.3g} 1/s with Stokes drag)"
        )
    ws = ", ".join(f"{k} {v * 100:.0f} %" for k, v in an.workspace_reachable.items())
    lines.append(f"  workspace points reachable at the scenario's limit {sc.current_limit_a:g} A: {ws}")
    pf = an.path
    if pf is not None:
        worst = int(np.argmax(pf.need_a))
        verdict = "every point holdable" if pf.all_feasible else (
            f"NOT holdable at {int((~pf.feasible).sum())} of {len(pf.feasible)} samples")
        lines.append(
            f"  reference path ({sc.total_mass_kg * 1e3:.2f} g to carry): {verdict}; hold current up to "
            f"{pf.need_a[worst]:.2f} A at {np.round(pf.points_m[worst] * 1e3, 1).tolist()} mm "
            f"(limit {pf.limit_a:g} A)"
        )
        held = (f"can be held down to {pf.lowest_held_m * 1e3:.1f} mm" if np.isfinite(pf.lowest_held_m)
                else "cannot be held even there")
        lines.append(
            f"  below the path's lowest point the ball {held}; the floor "
            f"({sc.workspace_lo_m[-1] * 1e3:.0f} mm) needs {pf.floor_need_a:.2f} A: "
            + ("a dropped ball cannot lift off" if pf.floor_need_a > pf.limit_a
               else "lift-off from the floor is possible")
        )
    for f in an.files:
        lines.append(f"  wrote {f}")
    lines.append(f"  elapsed {an.elapsed_s:.2f} s")
    return lines


def run(args: argparse.Namespace) -> int:
    import time

    from pentabot.sim.area import analyse
    from pentabot.model.scenario import load_scenario

    limits = parse_limits(args.limits)
    if args.resolution_mm is not None and not (0.1 <= args.resolution_mm <= 100):
        raise UsageError(f"--resolution-mm must be between 0.1 and 100 mm, got {args.resolution_mm}")
    res = args.resolution_mm * 1e-3 if args.resolution_mm is not None else None
    names = [s.strip() for s in args.scenario.split(",") if s.strip()]
    if not names:
        raise UsageError("--scenario needs at least one of 2d, 3d or a .toml path")
    out = Path(args.out)
    t0 = time.perf_counter()
    all_ok = True
    for name in names:
        sc = load_scenario(name)
        sub = out if len(names) == 1 else out / sc.name
        an = analyse(sc, sub, limits, res, quick=args.quick, progress_bar=not args.no_progress, weight=args.weight)
        for line in report(an):
            print(line, flush=True)
        all_ok &= all(ok for _, ok, _ in an.findings()) if sc.dim == 2 else True
    print(f"time of pentabot area: {time.perf_counter() - t0:.2f} s total")
    return 0 if all_ok else 1

