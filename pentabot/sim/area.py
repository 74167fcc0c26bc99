"""Controllable-region analysis (SPEC §4, paper Fig. 3): where some coil currents within a limit
hold the ball in equilibrium, for each polarity layout, plus the open-loop (Earnshaw) instability.

Method, 2D (exact, not a current grid). The magnetic force is homogeneous of degree one in the
currents: F(P; s I) = s F(P; I) for s > 0, because |B| is. With the polarity fixing the sign of each
current, every current pair is I = s u(theta), u = (p1 cos theta, p2 sin theta), theta in [0, pi/2],
s >= 0. An equilibrium F(P; I) = W e_up needs the direction alone to make F vertical and upward,
F_x(P; u(theta)) = 0 with F_y > 0, and then fixes the size, s = W / F_y. So for each point we find all
roots theta* of the scalar F_x(theta) on a fine angle grid (sign changes, refined by Illinois
regula falsi), and each root gives exactly one holding current s u(theta*). The point is reachable
with a limit L iff the smallest max_i |I_i| over its roots is <= L: one scan gives every limit, and
the only approximations are the root-finder's tolerance and root pairs closer than one angle step
(the fold at the region's edge). The paper's brute-force scan of (I1, I2) on a grid is
`grid_scan_residual` (the baseline in the tests and the bench).

Method, 3D (five currents). No such reduction to one dimension: per point, a bounded
Levenberg-Marquardt solve of F_net(P; I) = 0 with each current in its polarity's half of
[-L, L] (free-variable projection at the bounds, analytic dF/dI from `field`), from several starts;
reachable iff the residual falls below `REACH_TOL` times the net weight. Limits are nested (what a
smaller limit reaches, a larger one does too), so smaller limits are solved only where the larger
one succeeded, starting from its solution.

Earnshaw: at each equilibrium the stiffness K = dF/dr (`field.stiffness_batch`) has a positive
eigenvalue: the ball runs away along it at the rate sqrt(lambda/m_eff) without feedback. For the 2D
rig the plane is a slice of a 3D field, so the check is done both in the plane and with the
out-of-plane axis (the 2D coils embedded in 3D), where the theorem applies without exception.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import time
from dataclasses import dataclass, field as dc_field
from pathlib import Path
from collections.abc import Callable, Sequence

import numpy as np

from pentabot.errors import UsageError
from pentabot.model import field
from pentabot.model.scenario import Scenario

REACH_TOL = 1e-4  # an equilibrium: |F_net| below this fraction of the net weight
# An equilibrium needs a field the ball can follow: where the coils' fields cancel to below this
# fraction of their sum (field.field_cancellation), it is near-null and rejected.
MIN_FIELD_FRACTION = 0.05
WEIGHTS = ("paper", "net")  # what the currents balance: M g (the paper's) or gravity minus buoyancy
DEFAULT_LIMITS_A = (0.5, 1.0, 2.0)
SCAN_EXTENT_M = 0.3  # the paper's 0.3 m x 0.3 m square around the coils
N_ANGLES = 720  # angle grid of the 2D root search over the polarity quadrant (~0.125 deg); even, see below
N_ANGLES_QUICK = 180

Progress = Callable[[int], object]  # called with the units done since the last call


# ------------------------------------------------------------------ grids and layouts

def grid(
    center_m: Sequence[float] | np.ndarray, extent_m: float, resolution_m: float
) -> tuple[list[np.ndarray], np.ndarray]:
    """A regular grid of side `extent_m` around `center_m` (D,): per-axis coordinates and points (P, D).

    The points are in C order over the axes (last axis fastest); the axis coordinates include the
    centre when extent/resolution is even.
    """
    if not (resolution_m > 0 and extent_m > 0 and math.isfinite(resolution_m) and math.isfinite(extent_m)):
        raise UsageError(f"grid resolution and extent must be positive, got {resolution_m} m and {extent_m} m")
    half = int(round(0.5 * extent_m / resolution_m))
    offs = np.arange(-half, half + 1) * resolution_m
    axes = [float(c) + offs for c in center_m]
    mesh = np.meshgrid(*axes, indexing="ij")
    return axes, np.stack([m.ravel() for m in mesh], axis=-1)


def polarity_sets(scenario: Scenario) -> dict[str, np.ndarray]:
    """The layouts to compare: every coil the same sign, and the scenario's own (or opposite, 2D)."""
    c = scenario.n_coils
    own = np.where(np.asarray(scenario.polarity) >= 0, 1.0, -1.0)
    own = own * own[0]  # F is even in I: only relative signs matter
    sets = {"same": np.ones(c)}
    if np.any(own < 0):
        sets["opposite" if c == 2 else "scenario"] = own
    elif c == 2:
        sets["opposite"] = np.array([1.0, -1.0])
    return sets


def keepout_mask(points_m: np.ndarray, scenario: Scenario) -> np.ndarray:
    """True where the ball (centre at the point) would touch a coil: within the keep-out radius
    plus the ball radius of a coil centre, or within the coil's body (the winding's cylinder,
    [field] coil_outer_radius_m by coil_length_m, about its axis) grown by the ball radius."""
    ball = scenario.ball_radius_m
    d = points_m[:, None, :] - scenario.coil_centers_m[None]
    near = np.linalg.norm(d, axis=-1) < scenario.keepout_radius_m + ball
    along = np.einsum("pcd,cd->pc", d, scenario.coil_axes)
    radial = np.linalg.norm(d - along[..., None] * scenario.coil_axes[None], axis=-1)
    fm = scenario.field_model
    body = (np.abs(along) < 0.5 * fm.coil_length_m + ball) & (radial < fm.coil_outer_radius_m + ball)
    return np.any(near | body, axis=1)


def weighted(scenario: Scenario, weight: str) -> Scenario:
    """The scenario whose net weight the analysis balances: "paper" M g (no buoyancy: the fluid's
    density set to 0, as the paper's analysis), "net" gravity minus buoyancy (what the simulator
    and a rig in oil hold)."""
    if weight not in WEIGHTS:
        raise UsageError(f"weight must be one of {', '.join(WEIGHTS)}, got {weight!r}")
    if weight == "net" or scenario.fluid.density_kg_m3 == 0.0:
        return scenario
    # unchecked: a path or centre that M g puts out of reach is a finding of the analysis, not an error
    return scenario.with_overrides(check=False, fluid__density_kg_m3=0.0)


def null_field(points_m: np.ndarray, currents_a: np.ndarray, scenario: Scenario) -> np.ndarray:
    """True where a hold's field is near-null (MIN_FIELD_FRACTION); nan currents count as not."""
    cur = np.asarray(currents_a, dtype=float)
    ok = np.all(np.isfinite(cur), axis=1)
    out = np.zeros(len(cur), dtype=bool)
    if ok.any():
        out[ok] = field.field_cancellation(points_m[ok], cur[ok], scenario) < MIN_FIELD_FRACTION
    return out


def current_bounds(polarity: np.ndarray, limit_a: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-coil bounds: [0, L] for polarity +1, [-L, 0] for -1."""
    p = np.asarray(polarity, dtype=float)
    return np.where(p > 0, 0.0, -limit_a), np.where(p > 0, limit_a, 0.0)


# ------------------------------------------------------------------ 2D: exact root search

def _directions(polarity: np.ndarray, theta: np.ndarray) -> np.ndarray:
    return np.stack([polarity[0] * np.cos(theta), polarity[1] * np.sin(theta)], axis=-1)


def hold_currents_2d(
    points_m: np.ndarray,
    scenario: Scenario,
    polarity: np.ndarray,
    n_angles: int = N_ANGLES,
    chunk: int = 1024,
    progress: Progress | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """For a two-coil rig: the smallest holding current at each point and the currents, exactly.

    Returns (min_current_a (P,), currents_a (P, 2)): min_current_a is the least max_i |I_i| over all
    equilibria with the polarity's signs (inf where there is none). See the module docstring.
    """
    if scenario.n_coils != 2 or scenario.dim != 2:
        raise UsageError(
            f"hold_currents_2d needs a 2D two-coil scenario, got {scenario.dim}D with {scenario.n_coils} coils"
        )
    pts = np.asarray(points_m, dtype=float)
    p = np.asarray(polarity, dtype=float)
    n = pts.shape[0]
    weight = scenario.net_weight_n
    theta = np.linspace(0.0, 0.5 * np.pi, n_angles)
    dirs = _directions(p, theta)  # (T, 2)
    best = np.full(n, np.inf)
    best_i = np.full((n, 2), np.nan)
    for lo in range(0, n, chunk):
        sl = slice(lo, min(n, lo + chunk))
        m = sl.stop - sl.start
        pos = np.repeat(pts[sl], n_angles, axis=0)
        fx = field.magnetic_force(pos, np.tile(dirs, (m, 1)), scenario)[:, 0].reshape(m, n_angles)
        fx = np.where(np.isfinite(fx), fx, np.nan)
        change = fx[:, :-1] * fx[:, 1:] <= 0.0  # nan compares False: no root across a singularity
        ip, it = np.nonzero(change)
        if ip.size:
            th = _refine_roots(pts[sl][ip], scenario, p, theta[it], theta[it + 1], fx[ip, it], fx[ip, it + 1])
            u = _directions(p, th)
            f = field.magnetic_force(pts[sl][ip], u, scenario)
            up = f[:, 1] > 0
            s = np.where(up, weight / np.where(up, f[:, 1], 1.0), np.inf)
            cur = s[:, None] * u
            need = np.max(np.abs(cur), axis=1)
            order = np.lexsort((need, ip))  # by point, then by need: first per point is the least
            ip_o, first = np.unique(ip[order], return_index=True)
            sel = order[first]
            gi = sl.start + ip_o
            best[gi] = need[sel]
            best_i[gi] = np.where(np.isfinite(need[sel])[:, None], cur[sel], np.nan)
        if progress:
            progress(m)
    return best, best_i


def _refine_roots(
    pts: np.ndarray, scenario: Scenario, p: np.ndarray, a: np.ndarray, b: np.ndarray, fa: np.ndarray, fb: np.ndarray,
    iters: int = 40,
) -> np.ndarray:
    """Illinois regula falsi on F_x(theta) within brackets [a, b], vectorized over brackets."""
    a, b, fa, fb = a.copy(), b.copy(), fa.copy(), fb.copy()
    side = np.zeros(a.shape, dtype=int)
    for _ in range(iters):
        denom = fb - fa
        c = np.where(np.abs(denom) > 0, b - fb * (b - a) / np.where(denom == 0, 1.0, denom), 0.5 * (a + b))
        c = np.clip(c, np.minimum(a, b), np.maximum(a, b))
        fc = field.magnetic_force(pts, _directions(p, c), scenario)[:, 0]
        left = fa * fc > 0  # root in [c, b]
        # Illinois: halve the stale end's value when the same side is kept twice
        fb = np.where(left & (side == 1), 0.5 * fb, fb)
        fa = np.where(~left & (side == -1), 0.5 * fa, fa)
        a, fa = np.where(left, c, a), np.where(left, fc, fa)
        b, fb = np.where(left, b, c), np.where(left, fb, fc)
        side = np.where(left, 1, -1)
        if np.all(np.abs(b - a) < 1e-13):
            break
    return np.where(np.abs(fa) < np.abs(fb), a, b)


def grid_scan_residual(
    points_m: np.ndarray, scenario: Scenario, polarity: np.ndarray, limit_a: float, n_currents: int = 101
) -> np.ndarray:
    """The paper's method: scan the current pairs on a grid within the limit (polarity signs) and
    return, per point, the least |F_net| / net weight found (small where an equilibrium is near)."""
    lo, hi = current_bounds(polarity, limit_a)
    axes = [np.linspace(lo[i], hi[i], n_currents) for i in range(scenario.n_coils)]
    mesh = np.stack([m.ravel() for m in np.meshgrid(*axes, indexing="ij")], axis=-1)
    mesh = mesh[np.any(mesh != 0, axis=1)]
    out = np.empty(len(points_m))
    for i, pt in enumerate(np.asarray(points_m, dtype=float)):
        f = field.net_static_force(np.broadcast_to(pt, mesh.shape[:1] + pt.shape), mesh, scenario)
        out[i] = np.min(np.linalg.norm(f, axis=1)) / scenario.net_weight_n
    return out


# ------------------------------------------------------------------ any rig: bounded least squares

def _lm_step(jac: np.ndarray, resid: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """Damped minimum-norm Gauss-Newton step -J^T (J J^T + mu tr/D I)^-1 r, batched."""
    jjt = np.einsum("ndc,nec->nde", jac, jac)
    d = jjt.shape[-1]
    scale = np.trace(jjt, axis1=1, axis2=2) / d + 1e-30
    jjt = jjt + (mu * scale)[:, None, None] * np.eye(d)
    y = np.linalg.solve(jjt, resid[..., None])[..., 0]
    return -np.einsum("ndc,nd->nc", jac, y)


def _lm(pos: np.ndarray, cur: np.ndarray, scenario: Scenario, lo: np.ndarray, hi: np.ndarray, iters: int, tol: float):
    """Projected Levenberg-Marquardt from `cur` (N, C); returns (currents, |F_net|/W)."""
    weight = scenario.net_weight_n
    want = -field.static_force_offset(scenario)
    res = (field.magnetic_force(pos, cur, scenario) - want) / weight
    cost = np.einsum("nd,nd->n", res, res)
    mu = np.full(len(pos), 1e-4)
    eps = 1e-12 * max(1.0, float(np.max(np.abs(hi - lo))))
    for _ in range(iters):
        act = np.flatnonzero((cost > tol * tol) & (mu < 1e8))
        if act.size == 0:
            break
        ia, r = cur[act], res[act]
        jac = field.force_current_jacobian(pos[act], ia, scenario) / weight
        # freeze currents at a bound that the descent direction -J^T r pushes outward (the
        # bound-constrained optimality test), then take the step in the others
        desc = -np.einsum("ndc,nd->nc", jac, r)
        blocked = ((ia <= lo + eps) & (desc < 0)) | ((ia >= hi - eps) & (desc > 0))
        step = _lm_step(jac * ~blocked[:, None, :], r, mu[act])
        new = np.clip(ia + step, lo, hi)
        rnew = (field.magnetic_force(pos[act], new, scenario) - want) / weight
        cnew = np.einsum("nd,nd->n", rnew, rnew)
        ok = np.isfinite(cnew) & (cnew < cost[act])
        # stuck at a clearly non-zero minimum (unreachable from here): stop early
        stuck = ok & (cost[act] - cnew < 1e-3 * cost[act]) & (cnew > (100 * REACH_TOL) ** 2)
        g = act[ok]
        cur[g], res[g], cost[g] = new[ok], rnew[ok], cnew[ok]
        mu[g] *= 0.3
        mu[act[~ok]] *= 10.0
        mu[act[stuck]] = np.inf
    return cur, np.sqrt(cost)


def default_starts(polarity: np.ndarray, limit_a: float) -> list[np.ndarray]:
    """Starting currents: all coils at 30 % and 80 % of the limit, and one coil dominant at a time."""
    p = np.asarray(polarity, dtype=float)
    c = p.size
    starts = [0.3 * limit_a * p, 0.8 * limit_a * p]
    for j in range(c):
        w = np.full(c, 0.1)
        w[j] = 0.9
        starts.append(limit_a * w * p)
    return starts


def robust_starts(points_m: np.ndarray, scenario: Scenario, polarity: np.ndarray, limit_a: float,
                  n_random: int = 6, seed: int = 0) -> list[np.ndarray]:
    """The multi-start set: uniform 30 % of the limit, the best sampled direction, uniform 80 %,
    and `n_random` seeded random ones. Bounded least squares has local minima where a current sits
    at zero (its polarity bound), so diversity matters more than any single clever start."""
    n, c = len(points_m), scenario.n_coils
    p = np.asarray(polarity, dtype=float)
    rng = np.random.default_rng(seed)
    fixed = default_starts(p, limit_a)
    starts = [np.broadcast_to(fixed[0], (n, c)), sampled_starts(points_m, scenario, p, limit_a, k=1)[0],
              np.broadcast_to(fixed[1], (n, c))]
    starts += [np.broadcast_to(p * limit_a * rng.uniform(0.05, 1.0, c), (n, c)) for _ in range(n_random)]
    return starts


def solve_hold_currents(
    points_m: np.ndarray,
    scenario: Scenario,
    polarity: np.ndarray,
    limit_a: float,
    starts: Sequence[np.ndarray] | None = None,
    iters: int = 40,
    tol: float = 1e-9,
) -> tuple[np.ndarray, np.ndarray]:
    """Currents (P, C) with each |I_i| <= limit_a and the polarity's signs that zero the net static
    force, by bounded least squares from several starts; and the residual |F_net| / net weight (P,).

    A start may be (C,) or (P, C). Later starts run only where earlier ones did not converge.
    """
    pos = np.asarray(points_m, dtype=float)
    n, c = pos.shape[0], scenario.n_coils
    lo, hi = current_bounds(polarity, limit_a)
    best_i = np.full((n, c), np.nan)
    best_r = np.full(n, np.inf)
    for start in starts if starts is not None else robust_starts(pos, scenario, polarity, limit_a):
        todo = np.flatnonzero(best_r > tol)
        if todo.size == 0:
            break
        s = np.asarray(start, dtype=float)
        cur = np.clip(np.broadcast_to(s, (n, c))[todo] if s.ndim == 1 else s[todo], lo, hi).copy()
        cur, r = _lm(pos[todo], cur, scenario, lo, hi, iters, tol)
        better = r < best_r[todo]
        best_i[todo[better]], best_r[todo[better]] = cur[better], r[better]
    return best_i, best_r


# ------------------------------------------------------------------ maps over limits

@dataclass
class RegionMap:
    """Reachability of a grid of points for one polarity layout and several current limits."""

    polarity_name: str
    polarity: np.ndarray  # (C,)
    points_m: np.ndarray  # (P, D)
    excluded: np.ndarray  # (P,) inside a coil keep-out
    limits_a: tuple[float, ...]  # ascending
    reachable: np.ndarray  # (L, P) bool
    hold_current_a: np.ndarray  # (P, C): an equilibrium's currents at the smallest reaching limit (nan: none)
    min_current_a: np.ndarray  # (P,) max_i |I_i| of that equilibrium (2D: the least possible); inf: none
    cell_m3: float  # cell area (2D, m^2) or volume (3D, m^3)
    method: str

    def size(self, limit_index: int) -> float:
        """Reachable area (m^2) or volume (m^3) at one limit."""
        return float(np.count_nonzero(self.reachable[limit_index])) * self.cell_m3


def scan_2d(points_m: np.ndarray, scenario: Scenario, name: str, polarity: np.ndarray, limits_a: Sequence[float],
            resolution_m: float, n_angles: int = N_ANGLES, progress: Progress | None = None) -> RegionMap:
    """2D map by the exact root search: one scan serves every limit."""
    limits = tuple(sorted(float(x) for x in limits_a))
    excl = keepout_mask(points_m, scenario)
    need = np.full(len(points_m), np.inf)
    cur = np.full((len(points_m), 2), np.nan)
    keep = np.flatnonzero(~excl)
    need[keep], cur[keep] = hold_currents_2d(points_m[keep], scenario, polarity, n_angles, progress=progress)
    nulls = null_field(points_m, cur, scenario)
    need[nulls], cur[nulls] = np.inf, np.nan
    if progress and excl.any():
        progress(int(excl.sum()))
    reach = np.stack([need <= lim * (1 + 1e-9) for lim in limits])
    return RegionMap(name, np.asarray(polarity, float), points_m, excl, limits, reach, cur, need,
                     resolution_m**2, "exact angle-root search")


def sampled_starts(
    points_m: np.ndarray, scenario: Scenario, polarity: np.ndarray, limit_a: float, n_dirs: int = 128, k: int = 3,
    seed: int = 0, chunk: int = 512,
) -> list[np.ndarray]:
    """Informed starts from homogeneity: sample current directions u (max |u_i| = 1, the polarity's
    signs), scale each to s u with the s in [0, limit] that best matches the wanted force (F is
    linear in s), and keep the k best per point. Returns k arrays (P, C)."""
    rng = np.random.default_rng(seed)
    c = scenario.n_coils
    dirs = np.abs(rng.standard_normal((n_dirs, c)))
    dirs *= rng.random((n_dirs, c)) > 0.25  # some with coils off: the region's edges need them
    dirs[np.arange(n_dirs), rng.integers(0, c, n_dirs)] += 0.05
    dirs = dirs / np.max(dirs, axis=1, keepdims=True) * np.asarray(polarity, dtype=float)
    want = -field.static_force_offset(scenario)
    pts = np.asarray(points_m, dtype=float)
    n = len(pts)
    out = [np.empty((n, c)) for _ in range(k)]
    for lo in range(0, n, chunk):
        sl = slice(lo, min(n, lo + chunk))
        m = sl.stop - sl.start
        f = field.magnetic_force(np.repeat(pts[sl], n_dirs, axis=0), np.tile(dirs, (m, 1)), scenario)
        f = f.reshape(m, n_dirs, -1)
        ff = np.einsum("mkd,mkd->mk", f, f) + 1e-300
        s = np.clip(np.einsum("mkd,d->mk", f, want) / ff, 0.0, limit_a)
        r = np.einsum("mkd,mkd->mk", s[..., None] * f - want, s[..., None] * f - want)
        r = np.where(np.isfinite(r), r, np.inf)
        best = np.argsort(r, axis=1)[:, :k]
        for j in range(k):
            out[j][sl] = s[np.arange(m), best[:, j], None] * dirs[best[:, j]]
    return out


def _grow(reach: np.ndarray, hold: np.ndarray, cand_ok: np.ndarray, points_m: np.ndarray, shape: tuple[int, ...],
          scenario: Scenario, polarity: np.ndarray, limit_a: float, iters: int, max_passes: int = 200) -> None:
    """Region growing: retry unreachable grid points next to newly reached ones, starting from the
    neighbour's currents (the equilibrium currents vary continuously with position). In place."""
    dim = len(shape)
    r_grid = reach.reshape(shape)
    h_grid = hold.reshape(shape + (hold.shape[1],))
    ok_grid = cand_ok.reshape(shape)
    new = r_grid.copy()
    offsets = []
    for ax in range(dim):
        for sgn in (-1, 1):
            o = [0] * dim
            o[ax] = sgn
            offsets.append(tuple(o))
    for _ in range(max_passes):
        added = np.zeros(shape, dtype=bool)
        for o in offsets:
            # target index t = source index + o; a target is tried from a newly reached source
            src = tuple(slice(max(0, -d), s - max(0, d)) for d, s in zip(o, shape, strict=True))
            dst = tuple(slice(max(0, d), s - max(0, -d)) for d, s in zip(o, shape, strict=True))
            want = new[src] & ~r_grid[dst] & ok_grid[dst]
            if not want.any():
                continue
            idx_src = np.nonzero(want)
            sub_src = tuple(i + sl.start for i, sl in zip(idx_src, src, strict=True))
            sub_dst = tuple(i + sl.start for i, sl in zip(idx_src, dst, strict=True))
            flat_dst = np.ravel_multi_index(sub_dst, shape)
            start = h_grid[sub_src]
            cur, resid = solve_hold_currents(points_m[flat_dst], scenario, polarity, limit_a, [start], iters)
            ok = (resid < REACH_TOL) & ~null_field(points_m[flat_dst], cur, scenario)
            if ok.any():
                d_ok = tuple(i[ok] for i in sub_dst)
                r_grid[d_ok] = True
                h_grid[d_ok] = cur[ok]
                added[d_ok] = True
        if not added.any():
            break
        new = added


def scan_lsq(points_m: np.ndarray, scenario: Scenario, name: str, polarity: np.ndarray, limits_a: Sequence[float],
             cell_m3: float, iters: int = 40, progress: Progress | None = None,
             shape: tuple[int, ...] | None = None, n_dirs: int = 128) -> RegionMap:
    """Map by bounded least squares per point, nested over the limits (largest first).

    Starts per point: the larger limit's solution (scaled into the box), then `robust_starts`; then,
    on a grid (`shape`, C order), region growing from reached neighbours (`_grow`), which finds most points
    the multi-start misses.
    """
    limits = tuple(sorted(float(x) for x in limits_a))
    n, c = len(points_m), scenario.n_coils
    excl = keepout_mask(points_m, scenario)
    reach = np.zeros((len(limits), n), dtype=bool)
    hold = np.full((n, c), np.nan)
    cand = np.flatnonzero(~excl)
    prev: np.ndarray | None = None
    for li in range(len(limits) - 1, -1, -1):
        lim = limits[li]
        pts = points_m[cand]
        starts = robust_starts(pts, scenario, polarity, lim)
        if prev is not None:
            scale = np.minimum(1.0, lim / np.maximum(np.max(np.abs(prev), axis=1), 1e-30))
            starts = [prev * scale[:, None]] + starts
        cur, resid = solve_hold_currents(pts, scenario, polarity, lim, starts, iters)
        ok = (resid < REACH_TOL) & ~null_field(pts, cur, scenario)
        r_l = np.zeros(n, dtype=bool)
        r_l[cand[ok]] = True
        h_l = np.full((n, c), np.nan)
        h_l[cand[ok]] = cur[ok]
        if shape is not None:
            allowed = np.zeros(n, dtype=bool)
            allowed[cand] = True
            _grow(r_l, h_l, allowed, points_m, shape, scenario, polarity, lim, iters)
        reach[li] = r_l
        hold[r_l] = h_l[r_l]
        if progress:
            progress(1)
        cand = np.flatnonzero(r_l)
        prev = hold[cand]
        if cand.size == 0:
            if progress:
                progress(li)
            break
    need = np.where(np.isfinite(hold[:, 0]), np.max(np.abs(hold), axis=1), np.inf)
    return RegionMap(name, np.asarray(polarity, float), points_m, excl, limits, reach, hold, need, cell_m3,
                     "bounded least squares, sampled starts + region growing")


# ------------------------------------------------------------------ Earnshaw

def embed_2d_in_3d(scenario: Scenario) -> Scenario:
    """The 2D rig's coils as a 3D rig: (x, y_up) -> (x, 0, z_up); the 2D plane is y = 0."""
    if scenario.dim != 2:
        return scenario

    def lift(a: np.ndarray) -> np.ndarray:
        a = np.asarray(a, dtype=float)
        return np.insert(a, 1, 0.0, axis=-1)

    return dataclasses.replace(
        scenario,
        dim=3,
        coil_centers_m=lift(scenario.coil_centers_m),
        coil_axes=lift(scenario.coil_axes),
        workspace_center_m=lift(scenario.workspace_center_m),
        workspace_size_m=np.insert(scenario.workspace_size_m, 1, scenario.workspace_size_m[0]),
    )


@dataclass
class EarnshawReport:
    """Open-loop stiffness eigenvalues at equilibria: how many are unstable, and how fast."""

    n: int
    eigenvalues_n_m: np.ndarray  # (n, D) ascending
    unstable_fraction: float  # with a positive eigenvalue (in the rig's own dimensions)
    unstable_fraction_3d: float  # 2D rigs: including the out-of-plane axis; 3D: same as above
    max_eigenvalue_n_m: float
    median_max_eigenvalue_n_m: float
    max_growth_rate_1_s: float  # sqrt(lambda_max / m_eff), no drag
    median_growth_rate_1_s: float
    median_growth_rate_drag_1_s: float  # with the fluid's Stokes drag: (-c + sqrt(c^2 + 4 m lambda)) / 2m
    extra: dict = dc_field(default_factory=dict)


def earnshaw(points_m: np.ndarray, currents_a: np.ndarray, scenario: Scenario, max_points: int = 4000,
             seed: int = 0) -> EarnshawReport:
    """Eigenvalues of K = dF_net/dr at equilibria (a seeded sample of at most `max_points`)."""
    pts = np.asarray(points_m, dtype=float)
    cur = np.asarray(currents_a, dtype=float)
    if len(pts) > max_points:
        idx = np.sort(np.random.default_rng(seed).choice(len(pts), max_points, replace=False))
        pts, cur = pts[idx], cur[idx]
    if len(pts) == 0:
        nan = float("nan")
        return EarnshawReport(0, np.zeros((0, scenario.dim)), nan, nan, nan, nan, nan, nan, nan)
    eig = np.linalg.eigvalsh(field.stiffness_batch(pts, cur, scenario))
    lam_max = eig[:, -1]
    # relative tolerance: an eigenvalue counts as positive above 1e-9 of the largest magnitude
    tol = 1e-9 * np.max(np.abs(eig), axis=1)
    unstable = lam_max > tol
    if scenario.dim == 2:
        sc3 = embed_2d_in_3d(scenario)
        eig3 = np.linalg.eigvalsh(field.stiffness_batch(np.insert(pts, 1, 0.0, axis=1), cur, sc3))
        unstable3 = eig3[:, -1] > 1e-9 * np.max(np.abs(eig3), axis=1)
        frac3 = float(np.mean(unstable3))
    else:
        frac3 = float(np.mean(unstable))
    m = scenario.effective_mass_kg
    c = scenario.linear_drag_n_s_m
    pos_l = np.maximum(lam_max, 0.0)
    rate = np.sqrt(pos_l / m)
    rate_drag = (-c + np.sqrt(c * c + 4 * m * pos_l)) / (2 * m)
    return EarnshawReport(
        n=len(pts),
        eigenvalues_n_m=eig,
        unstable_fraction=float(np.mean(unstable)),
        unstable_fraction_3d=frac3,
        max_eigenvalue_n_m=float(np.max(lam_max)),
        median_max_eigenvalue_n_m=float(np.median(lam_max)),
        max_growth_rate_1_s=float(np.max(rate)),
        median_growth_rate_1_s=float(np.median(rate)),
        median_growth_rate_drag_1_s=float(np.median(rate_drag)),
    )


# ------------------------------------------------------------------ outputs

def write_csv(path: Path, maps: Sequence[RegionMap], grid_name: str | None = None, append: bool = False) -> None:
    """One row per point, layout and limit: coordinates, polarity, limit, reachable, min current."""
    dim = maps[0].points_m.shape[1]
    names = ["x_m", "y_m", "z_m"][:dim]
    new = not (append and path.exists())
    with open(path, "a" if append else "w", newline="") as fh:
        w = csv.writer(fh)
        if new:
            w.writerow(
                names
                + (["grid"] if grid_name else [])
                + ["polarity", "limit_a", "reachable", "min_current_a", "excluded"]
            )
        for mp in maps:
            need = ["" if not np.isfinite(x) else f"{x:.5g}" for x in mp.min_current_a]
            for li, lim in enumerate(mp.limits_a):
                for i, pt in enumerate(mp.points_m):
                    row = [f"{v:.6g}" for v in pt] + ([grid_name] if grid_name else [])
                    reach = bool(mp.reachable[li, i])
                    row += [mp.polarity_name, f"{lim:g}", int(reach), need[i] if reach else "", int(mp.excluded[i])]
                    w.writerow(row)


def _band(mp: RegionMap) -> np.ndarray:
    """Index of the smallest limit that reaches each point, nan where none."""
    band = np.full(len(mp.points_m), np.nan)
    for li in range(len(mp.limits_a) - 1, -1, -1):
        band[mp.reachable[li]] = li
    return band


def _draw_coils(ax, scenario: Scenario, axes_idx: tuple[int, int]) -> None:
    """Coil centres (squares), axes (arrows) and keep-out circles, projected on the plane."""
    from matplotlib.patches import Circle

    i, j = axes_idx
    for c, n in zip(scenario.coil_centers_m, scenario.coil_axes, strict=True):
        ax.add_patch(Circle((c[i], c[j]), scenario.keepout_radius_m, fill=False, ls=":", lw=0.8, color="0.4"))
        ax.plot(c[i], c[j], "s", color="k", ms=5)
        ax.annotate("", xy=(c[i] + 0.025 * n[i], c[j] + 0.025 * n[j]), xytext=(c[i], c[j]),
                    arrowprops=dict(arrowstyle="->", color="k", lw=1.2))


def _draw_workspace(ax, scenario: Scenario, axes_idx: tuple[int, int]) -> None:
    from matplotlib.patches import Rectangle

    i, j = axes_idx
    lo, size = scenario.workspace_lo_m, scenario.workspace_size_m
    ax.add_patch(Rectangle((lo[i], lo[j]), size[i], size[j], fill=False, ec="red", lw=1.5, ls="--", label="workspace"))
    if scenario.episode.target_mode == "path":  # the transport's reference path
        from pentabot.model.targets import path_target_at

        way = np.asarray(scenario.episode.path_waypoints_m, float)
        t = np.linspace(0.0, len(way) * scenario.episode.path_leg_s, 200)
        pts = path_target_at(t, way, scenario.episode.path_leg_s)
        ax.plot(pts[:, i], pts[:, j], color="orange", lw=1.2)


def _panel(ax, mp: RegionMap, shape: tuple[int, int], coords: tuple[np.ndarray, np.ndarray], colors, title: str,
           unit: str, scale: float) -> None:
    import numpy.ma as ma
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch

    band = _band(mp).reshape(shape)
    n_l = len(mp.limits_a)
    cmap = ListedColormap(colors[:n_l])
    ax.pcolormesh(coords[0], coords[1], ma.masked_invalid(band).T, cmap=cmap,
                  norm=BoundaryNorm(np.arange(-0.5, n_l + 0.5), n_l), shading="nearest")
    handles = [Patch(color=colors[li], label=f"|I| <= {lim:g} A: {mp.size(li) * scale:.3g} {unit}")
               for li, lim in enumerate(mp.limits_a)]
    ax.legend(handles=handles, loc="lower left", fontsize=7, framealpha=0.85)
    ax.set_title(title, fontsize=9)
    ax.set_aspect("equal")


def plot_2d(path: Path, maps: Sequence[RegionMap], axes_m: list[np.ndarray], scenario: Scenario) -> None:
    """Paper Fig. 3: one panel per polarity layout, regions per current limit, coils and workspace."""
    from pentabot.extras import pyplot

    plt = pyplot("the area figure")

    colors = ["#08306b", "#2171b5", "#6baed6", "#c6dbef", "#f7fbff"]
    fig, axs = plt.subplots(1, len(maps), figsize=(5.2 * len(maps), 5.0), squeeze=False)
    shape = (len(axes_m[0]), len(axes_m[1]))
    for k, (ax, mp) in enumerate(zip(axs[0], maps, strict=True)):
        letter = "ABCD"[k]
        _panel(ax, mp, shape, (axes_m[0], axes_m[1]), colors, f"({letter}) {mp.polarity_name} polarity "
               f"{mp.polarity.astype(int).tolist()}", "cm$^2$", 1e4)
        _draw_coils(ax, scenario, (0, 1))
        _draw_workspace(ax, scenario, (0, 1))
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    fig.suptitle(f"Controllable area, scenario {scenario.name} (equilibria F_net = 0)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def plot_3d_slices(path: Path, slices: dict[str, list[RegionMap]], slice_axes: dict[str, list[np.ndarray]],
                   scenario: Scenario) -> None:
    """xz and xy slices through the workspace centre, one row per polarity layout."""
    from pentabot.extras import pyplot

    plt = pyplot("the area figure")

    colors = ["#00441b", "#238b45", "#74c476", "#c7e9c0", "#f7fcf5"]
    planes = list(slices)
    n_rows = len(slices[planes[0]])
    fig, axs = plt.subplots(n_rows, len(planes), figsize=(5.0 * len(planes), 4.8 * n_rows), squeeze=False)
    for col, plane in enumerate(planes):
        idx = (0, 2) if plane == "xz" else (0, 1)
        ax_m = slice_axes[plane]
        for row, mp in enumerate(slices[plane]):
            ax = axs[row, col]
            other = "y" if plane == "xz" else "z"
            at = scenario.workspace_center_m[1 if plane == "xz" else 2]
            _panel(ax, mp, (len(ax_m[0]), len(ax_m[1])), (ax_m[0], ax_m[1]), colors,
                   f"{mp.polarity_name} polarity, {plane} slice at {other} = {at * 1e3:.0f} mm", "cm$^2$", 1e4)
            _draw_coils(ax, scenario, idx)
            _draw_workspace(ax, scenario, idx)
            ax.set_xlabel(f"{plane[0]} (m)")
            ax.set_ylabel(f"{plane[1]} (m)")
    fig.suptitle(f"Reachable equilibria, scenario {scenario.name}: slices through the workspace centre", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


# ------------------------------------------------------------------ the analysis

@dataclass
class PathFeasibility:
    """Whether a scenario's reference path (target_mode "path") can be held everywhere, and how low
    the ball can be held at all (the floor: can a dropped ball lift off?)."""

    points_m: np.ndarray  # (P, D) samples along one lap
    need_a: np.ndarray  # (P,) largest |I| of the hold currents at each sample (inf where none)
    feasible: np.ndarray  # (P,) bool: held within the limit, field not near-null, clear of the coils
    limit_a: float
    floor_need_a: float  # largest |I| to hold the ball just above the floor below the path's lowest point
    lowest_held_m: float  # lowest height (last axis) holdable within the limit below that point

    @property
    def all_feasible(self) -> bool:
        return bool(self.feasible.all())


def path_feasibility(scenario: Scenario, samples: int = 240) -> PathFeasibility:
    """The hold currents along one lap of the scenario's path and down to the floor below its lowest point."""
    from pentabot.model.targets import path_target_at

    way = np.asarray(scenario.episode.path_waypoints_m, float)
    leg = scenario.episode.path_leg_s
    t = np.linspace(0.0, len(way) * leg, samples, endpoint=False)
    pts = path_target_at(t, way, leg)
    lim = scenario.current_limit_a
    cur, resid = field.hold_currents(pts, scenario, limit_a=1e3)  # the need, unconstrained by the limit
    need = np.where(resid < REACH_TOL, np.abs(cur).max(axis=1), np.inf)
    ok = feasible_points(pts, scenario)
    low = pts[int(np.argmin(pts[:, -1]))].copy()
    floor_y = scenario.workspace_lo_m[-1]
    column = np.repeat(low[None], 200, axis=0)
    column[:, -1] = np.linspace(low[-1], floor_y, 200)
    ccur, cres = field.hold_currents(column, scenario, limit_a=1e3)
    cneed = np.where(cres < REACH_TOL, np.abs(ccur).max(axis=1), np.inf)
    held = np.flatnonzero(cneed <= lim)
    lowest = float(column[held[-1], -1]) if held.size else float("nan")
    return PathFeasibility(pts, need, ok, float(lim), float(cneed[-1]), lowest)


@dataclass
class AreaAnalysis:
    """Everything `pentabot area` prints for one scenario."""

    scenario: Scenario
    maps: list[RegionMap]  # 2D: the plane; 3D: the volume grid
    slices: dict[str, list[RegionMap]]  # 3D only: "xz", "xy"
    earnshaw: dict[str, EarnshawReport]  # per polarity layout, at the largest limit
    workspace_reachable: dict[str, float]  # fraction of workspace grid points reachable at the scenario's limit
    files: list[Path]
    elapsed_s: float
    resolution_m: float
    weight: str = "paper"
    path: PathFeasibility | None = None  # scenarios with a continuous reference path (transport)

    def findings(self) -> list[tuple[str, bool, str]]:
        """The paper's two findings as (claim, holds, numbers); for 3D the same checks (the paper
        states them for its 2D analysis only)."""
        by = {m.polarity_name: m for m in self.maps}
        out: list[tuple[str, bool, str]] = []
        other = "opposite" if "opposite" in by else "scenario"
        unit, scale = ("cm^2", 1e4) if self.scenario.dim == 2 else ("cm^3", 1e6)
        if "same" in by and other in by:
            s, o = by["same"], by[other]
            ok = all(o.size(i) > s.size(i) for i in range(len(s.limits_a)))
            nums = ", ".join(f"{lim:g} A: {o.size(i) * scale:.4g} vs {s.size(i) * scale:.4g} {unit}"
                             for i, lim in enumerate(s.limits_a))
            out.append((f"{other} polarity gives a larger region than same polarity", ok, nums))
        for mp in self.maps:
            sizes = [mp.size(i) for i in range(len(mp.limits_a))]
            ok = all(b > a for a, b in zip(sizes, sizes[1:], strict=False))
            nums = (
                " < ".join(f"{x * scale:.4g}" for x in sizes)
                + f" {unit} at "
                + ", ".join(f"{x:g}" for x in mp.limits_a)
                + " A"
            )
            out.append((f"a larger current range gives a larger region ({mp.polarity_name} polarity)", ok, nums))
        return out


def analyse(
    scenario: Scenario,
    out_dir: Path | None,
    limits_a: Sequence[float] = DEFAULT_LIMITS_A,
    resolution_m: float | None = None,
    quick: bool = False,
    progress_bar: bool = True,
    weight: str = "paper",
) -> AreaAnalysis:
    """Run the controllable-region analysis of one scenario; write figures and CSV into `out_dir`.
    `weight`: what the currents balance, "paper" (M g, the default: the paper's analysis) or
    "net" (gravity minus the fluid's buoyancy: what the simulator and a rig in oil hold)."""
    from tqdm import tqdm

    t0 = time.perf_counter()
    scenario = weighted(scenario, weight)
    limits = tuple(sorted(float(x) for x in limits_a))
    if not limits or any(not (math.isfinite(x) and x > 0) for x in limits):
        raise UsageError(f"current limits must be positive numbers, got {list(limits_a)}")
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    layouts = polarity_sets(scenario)
    files: list[Path] = []
    slices: dict[str, list[RegionMap]] = {}
    if scenario.dim == 2:
        res = resolution_m or (0.015 if quick else 0.005)
        center = scenario.coil_centers_m.mean(axis=0)
        axes_m, pts = grid(center, SCAN_EXTENT_M, res)
        n_ang = N_ANGLES_QUICK if quick else N_ANGLES
        maps = []
        with tqdm(total=len(pts) * len(layouts), desc=f"area {scenario.name}", unit="pt",
                  disable=not progress_bar, leave=False) as bar:
            for name, pol in layouts.items():
                if scenario.n_coils == 2:
                    maps.append(scan_2d(pts, scenario, name, pol, limits, res, n_ang, progress=bar.update))
                else:  # a 2D rig with more coils: no 1-D reduction
                    maps.append(
                        scan_lsq(
                            pts,
                            scenario,
                            name,
                            pol,
                            limits,
                            res**2,
                            progress=lambda k: bar.update(k * len(pts) // len(limits)),
                        )
                    )
        if out_dir is not None:
            files += [out_dir / "area_2d.png", out_dir / "area_2d.csv"]
            plot_2d(files[0], maps, axes_m, scenario)
            write_csv(files[1], maps)
    else:
        res = resolution_m or (0.03 if quick else 0.01)
        slice_res = resolution_m or (0.015 if quick else 0.005)
        extent = 0.18 if quick else SCAN_EXTENT_M
        center = scenario.coil_centers_m.mean(axis=0)
        axes_m, pts = grid(center, extent, res)
        center = scenario.workspace_center_m  # the slices go through the workspace centre
        plane_axes: dict[str, list[np.ndarray]] = {}
        plane_pts: dict[str, np.ndarray] = {}
        for plane, keep in (("xz", (0, 2)), ("xy", (0, 1))):
            a2, p2 = grid(center[list(keep)], extent, slice_res)
            full = np.repeat(center[None], len(p2), axis=0)
            full[:, list(keep)] = p2
            plane_axes[plane], plane_pts[plane] = a2, full
        units = len(layouts) * len(limits) * 3
        maps = []
        iters = 25 if quick else 40
        with tqdm(
            total=units, desc=f"area {scenario.name}", unit="solve", disable=not progress_bar, leave=False
        ) as bar:
            for name, pol in layouts.items():
                maps.append(scan_lsq(pts, scenario, name, pol, limits, res**3, iters, progress=bar.update,
                                     shape=tuple(len(a) for a in axes_m)))
                for plane in ("xz", "xy"):
                    slices.setdefault(plane, []).append(
                        scan_lsq(
                            plane_pts[plane],
                            scenario,
                            name,
                            pol,
                            limits,
                            slice_res**2,
                            iters,
                            progress=bar.update,
                            shape=tuple(len(a) for a in plane_axes[plane]),
                        )
                    )
        if out_dir is not None:
            files += [out_dir / "area_3d_slices.png", out_dir / "area_3d.csv"]
            plot_3d_slices(files[0], slices, plane_axes, scenario)
            write_csv(files[1], maps, grid_name="volume")
            for plane in ("xz", "xy"):
                write_csv(files[1], slices[plane], grid_name=plane, append=True)
    ears: dict[str, EarnshawReport] = {}
    for mp in maps:
        ok = mp.reachable[-1]
        ears[mp.polarity_name] = earnshaw(mp.points_m[ok], mp.hold_current_a[ok], scenario)
    ws_frac = _workspace_fraction(scenario, layouts, quick)
    path = path_feasibility(scenario) if scenario.episode.target_mode == "path" else None
    if path is not None and out_dir is not None and scenario.dim == 2:
        files.append(out_dir / "path_hold_current.png")
        plot_path(files[-1], path, scenario, weight)
    return AreaAnalysis(scenario, maps, slices, ears, ws_frac, files, time.perf_counter() - t0, res, weight, path)


def plot_path(path: Path, pf: PathFeasibility, scenario: Scenario, weight: str) -> None:
    """The hold current along the reference path against the current limit."""
    from pentabot.extras import pyplot

    plt = pyplot("the path figure")
    fig, ax = plt.subplots(figsize=(6.4, 3.2))
    s = np.arange(len(pf.need_a)) / len(pf.need_a) * len(scenario.episode.path_waypoints_m)
    ax.plot(s, np.where(np.isfinite(pf.need_a), pf.need_a, np.nan), label="hold current needed (max over coils)")
    ax.axhline(pf.limit_a, color="red", ls="--", label=f"current limit {pf.limit_a:g} A")
    bad = ~pf.feasible
    if bad.any():
        ax.plot(s[bad], np.minimum(pf.need_a[bad], 2 * pf.limit_a), "rx", ms=3, label="not holdable")
    ax.set_xlabel("position along the path (legs)")
    ax.set_ylabel("|I| (A)")
    ax.set_ylim(0, 1.3 * max(pf.limit_a, float(np.nanmax(np.where(np.isfinite(pf.need_a), pf.need_a, np.nan)))))
    weight_text = "M g" if weight == "paper" else "net of buoyancy"
    ax.set_title(f"{scenario.name}: {scenario.total_mass_kg * 1e3:.2f} g ({weight_text}); the floor needs "
                 f"{pf.floor_need_a:.2f} A, lowest hold {pf.lowest_held_m * 1e3:.1f} mm", fontsize=8)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _workspace_fraction(scenario: Scenario, layouts: dict[str, np.ndarray], quick: bool) -> dict[str, float]:
    """Fraction of a grid over the workspace box that the scenario's current limit reaches."""
    n = 5 if quick else 9
    axes = [np.linspace(lo, hi, n) for lo, hi in zip(scenario.workspace_lo_m, scenario.workspace_hi_m, strict=True)]
    pts = np.stack([m.ravel() for m in np.meshgrid(*axes, indexing="ij")], axis=-1)
    out = {}
    for name, pol in layouts.items():
        if scenario.n_coils == 2 and scenario.dim == 2:
            need, cur = hold_currents_2d(pts, scenario, pol, N_ANGLES_QUICK if quick else N_ANGLES)
            ok = (need <= scenario.current_limit_a) & ~null_field(pts, cur, scenario)
        else:
            cur, r = solve_hold_currents(pts, scenario, pol, scenario.current_limit_a)
            ok = (r < REACH_TOL) & ~null_field(pts, cur, scenario)
        out[name] = float(np.mean(ok))
    return out


def feasible_points(points_m: np.ndarray, scenario: Scenario, limit_a: float | None = None) -> np.ndarray:
    """Whether each point (P, D) can be held on `scenario` (its net weight, its polarity, |I| within
    `limit_a`, default its current limit), with a field that is not near-null and the ball clear
    of every coil: the physical feasibility of a target (the robustness bench asks this)."""
    pts = np.atleast_2d(np.asarray(points_m, dtype=float))
    lim = scenario.current_limit_a if limit_a is None else float(limit_a)
    cur, resid = field.hold_currents(pts, scenario, limit_a=lim)
    return (resid < REACH_TOL) & ~null_field(pts, cur, scenario) & ~keepout_mask(pts, scenario)


# ------------------------------------------------------------------ `pentabot bench area`

