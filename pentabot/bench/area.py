"""`pentabot bench area`: time of the controllable-region scan (pentabot.sim.area), the exact
2D angle-root search against the paper's brute-force current-grid scan, in the same run."""

from __future__ import annotations

from pentabot import cli_args as ca

import time

import numpy as np

from pentabot.errors import UsageError
from pentabot.model.scenario import load_scenario
from pentabot.sim.area import (
    DEFAULT_LIMITS_A, N_ANGLES, SCAN_EXTENT_M, analyse, grid, grid_scan_residual, polarity_sets, scan_2d,
)


def add_arguments(parser) -> None:
    """Options of `pentabot bench area`."""
    parser.add_argument("--repeats", type=ca.integer(1, 1000), default=3, help="repeats of each timing (median)")
    parser.add_argument("--sample", type=ca.integer(1, 100000), default=60,
                        help="grid points timed with the paper's current-grid scan")
    parser.add_argument("--n-currents", type=ca.integer(2, 100000), default=201,
                        help="paper's scan: current values per coil")
    parser.add_argument("--with-3d", action="store_true", help="also time the 3D analysis (minutes)")


def run(args) -> int:
    """Time of `pentabot area` (2D, full grid), against the paper's brute-force current-grid scan
    (timed on a sample of points and scaled to the grid), in the same run."""
    if args.repeats < 1 or args.sample < 1 or args.n_currents < 2:
        raise UsageError("--repeats, --sample must be >= 1 and --n-currents >= 2")
    sc = load_scenario("2d")
    _, pts = grid(sc.coil_centers_m.mean(axis=0), SCAN_EXTENT_M, 0.005)
    pol = polarity_sets(sc)
    t_exact = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        for name, p in pol.items():
            scan_2d(pts, sc, name, p, DEFAULT_LIMITS_A, 0.005)
        t_exact.append(time.perf_counter() - t0)
    sample = pts[np.random.default_rng(0).choice(len(pts), min(args.sample, len(pts)), replace=False)]
    t_grid = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        for p in pol.values():
            for lim in DEFAULT_LIMITS_A:
                grid_scan_residual(sample, sc, p, lim, args.n_currents)
        t_grid.append((time.perf_counter() - t0) * len(pts) / len(sample))
    te, tg = float(np.median(t_exact)), float(np.median(t_grid))
    print(
        f"2D area scan, {len(pts)} points x {len(pol)} layouts x {len(DEFAULT_LIMITS_A)} limits (median of "
        f"{args.repeats}):"
    )
    print(f"  exact angle-root search ({N_ANGLES} angles, all limits at once): {te:8.2f} s")
    print(
        f"  paper's current-grid scan ({args.n_currents}^2 currents per limit):  {tg:8.2f} s (extrapolated from "
        f"{len(sample)} points)"
    )
    print(f"  speed-up: {tg / te:.1f}x")
    if args.with_3d:
        t0 = time.perf_counter()
        analyse(load_scenario("3d"), None, progress_bar=False)
        print(
            f"3D analysis (volume grid 10 mm + two 5 mm slices, 2 layouts x 3 limits): {time.perf_counter() - t0:.1f} s"
        )
    return 0
