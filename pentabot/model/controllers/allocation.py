"""Current allocation: the coil currents that make the field model produce a wanted force at a point.

The dipole model's force is positively homogeneous of degree one in the currents,
F(a I) = a F(I) for a > 0, so its linearization about operating currents I0 is exactly
F(I) ~ J(I0) I with J = dF/dI at I0 (Euler's theorem). Both baselines solve, at the ball's
position, the box-constrained regularized least squares

    min_I |J I - F_w|^2 / F_s^2 + damping |I - I0|^2 + reg |I|^2,   lower <= I <= upper

(F_s: the ball's weight, so the weights are dimensionless per A^2). The PID baseline solves it
once per control period about the previous currents; the model-based one iterates it
(Gauss-Newton with damping, OctoMag-style) until F(I) matches F_w. The bounds carry the
polarity constraint: each coil keeps its preferred sign (SPEC §3), so the ball never flips.
The force and its Jacobian come from pentabot.model.field: the field model exists once.
"""

from __future__ import annotations

import math

import numpy as np

from pentabot.model import field


def max_current_a(scenario) -> float:
    """Largest current magnitude a coil may carry (the scenario's limit, itself <= supply_v / R)."""
    return float(min(scenario.current_limit_a, scenario.max_current_a))


def current_bounds(scenario, use_polarity: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Per-coil (lower_a, upper_a); with `use_polarity` each coil is kept on its preferred sign."""
    i_max = max_current_a(scenario)
    pol = np.asarray(scenario.polarity, float)
    if not use_polarity:
        return np.full(pol.shape, -i_max), np.full(pol.shape, i_max)
    lower = np.where(pol > 0, 0.0, -i_max)
    upper = np.where(pol > 0, i_max, 0.0)
    return lower, upper


def static_load_n(scenario) -> np.ndarray:
    """Gravity plus buoyancy (D,), N: what the magnetic force must cancel to hold the ball."""
    return field.static_force_offset(scenario)


def field_at(pos_m: np.ndarray, scenario) -> field.CoilFieldAt:
    """The coils' fields and their gradients at the ball's position `pos_m` (D,), evaluated once:
    every linearization of one period (Gauss-Newton iterates, restart candidates) is at the same
    point, so only the current-dependent products are repeated (field.CoilFieldAt)."""
    return field.CoilFieldAt(np.asarray(pos_m, float)[None, :], scenario)


def force_jacobian(pos_m: np.ndarray, currents_a: np.ndarray, scenario) -> np.ndarray:
    """dF/dI (D, C) of the magnetic force at `pos_m` (D,) about `currents_a` (C,), analytic."""
    return field_at(pos_m, scenario).current_jacobian(currents_a)[0]


def solve_spd(h: np.ndarray, g: np.ndarray) -> np.ndarray:
    """x with H x = g for a small symmetric positive definite H (n <= 5 coils): Cholesky in plain
    floats. np.linalg.solve's per-call overhead (array checks, an errstate context) is ~20 µs,
    several times the arithmetic at this size, and a controller solves 3-12 of these a period.
    A matrix that is not positive definite (it cannot be here: H = J'J + (damping + reg) I) goes
    to np.linalg.solve."""
    n = g.shape[0]
    a, b = h.tolist(), g.tolist()
    low = [[0.0] * n for _ in range(n)]
    for i in range(n):
        row_i = low[i]
        for j in range(i + 1):
            row_j = low[j]
            acc = a[i][j]
            for k in range(j):
                acc -= row_i[k] * row_j[k]
            if i == j:
                if acc <= 0.0:
                    return np.linalg.solve(h, g)
                row_i[i] = math.sqrt(acc)
            else:
                row_i[j] = acc / row_j[j]
    y = [0.0] * n
    for i in range(n):
        acc = b[i]
        for k in range(i):
            acc -= low[i][k] * y[k]
        y[i] = acc / low[i][i]
    x = [0.0] * n
    for i in range(n - 1, -1, -1):
        acc = y[i]
        for k in range(i + 1, n):
            acc -= low[k][i] * x[k]
        x[i] = acc / low[i][i]
    return np.array(x)


def box_qp(h: np.ndarray, g: np.ndarray, lower: np.ndarray, upper: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """Minimize 1/2 x'Hx - g'x subject to lower <= x <= upper (H positive definite, small n).

    A primal active-set method: exact in at most a few iterations for n <= 5 coils.
    """
    n = g.size
    x = solve_spd(h, g)
    if (x >= lower).all() and (x <= upper).all():  # the common case: no bound active
        return x
    x = np.clip(np.asarray(x0, float), lower, upper)
    fixed = (x <= lower) | (x >= upper)
    tol = 1e-12 * (1.0 + np.abs(g).max())
    for _ in range(6 * n + 6):
        free = ~fixed
        p = np.zeros(n)
        if free.any():
            rhs = g[free] - h[np.ix_(free, fixed)] @ x[fixed]
            p[free] = solve_spd(h[np.ix_(free, free)], rhs) - x[free]
        if np.abs(p).max() <= 1e-12:
            grad = h @ x - g
            # Lagrange multipliers of the active bounds must be non-negative at the optimum.
            lam = np.where(x <= lower, grad, -grad)
            lam[~fixed] = np.inf
            j = int(np.argmin(lam))
            if lam[j] >= -tol:
                return x
            fixed[j] = False
            continue
        alpha, block = 1.0, -1
        for j in np.nonzero(free)[0]:
            if p[j] < 0:
                a = (lower[j] - x[j]) / p[j]
            elif p[j] > 0:
                a = (upper[j] - x[j]) / p[j]
            else:
                continue
            if a < alpha:
                alpha, block = a, j
        x = x + alpha * p
        if block >= 0:
            x[block] = lower[block] if p[block] < 0 else upper[block]
            fixed[block] = True
    return np.clip(x, lower, upper)


def candidate_starts(scenario) -> list[np.ndarray]:
    """Directions to start the solvers from: every coil at its preferred sign, and the same with
    one coil off. The problem is not convex: with the polarity bounds a start can end on a
    boundary minimum (coils at zero, force wrong); one of these starts reaches the good one."""
    pol = np.asarray(scenario.polarity, float)
    out = [pol.copy()]
    for j in range(pol.size):
        d = pol.copy()
        d[j] = 0.0
        out.append(d)
    return out


def initial_currents(
    at: field.CoilFieldAt, force_n: np.ndarray, scenario, lower: np.ndarray, upper: np.ndarray,
    direction: np.ndarray | None = None,
) -> np.ndarray:
    """A start for the solvers at the point `at` (field_at): `direction` (default: the polarity)
    scaled to best give `force_n`."""
    d = np.asarray(scenario.polarity if direction is None else direction, float)
    f_dir = at.current_jacobian(d)[0] @ d  # F(d) = J(d) d
    scale = max(float(f_dir @ force_n) / max(float(f_dir @ f_dir), 1e-30), 0.05)
    return np.clip(scale * d, lower, upper)


def _qp_step(jac_scaled: np.ndarray, want_scaled: np.ndarray, op: np.ndarray, lower: np.ndarray,
             upper: np.ndarray, damping: float, reg: float) -> np.ndarray:
    h = jac_scaled.T @ jac_scaled
    h.flat[:: op.size + 1] += damping + reg  # + (damping + reg) I, without building I
    g = jac_scaled.T @ want_scaled + damping * op
    return box_qp(h, g, lower, upper, op)


def allocate_step(
    pos_m: np.ndarray,
    force_n: np.ndarray,
    currents_op_a: np.ndarray,
    scenario,
    lower: np.ndarray,
    upper: np.ndarray,
    force_scale_n: float,
    damping: float,
    reg: float,
) -> np.ndarray:
    """One linearized allocation about `currents_op_a`: the box-constrained least squares above."""
    op = np.asarray(currents_op_a, float)
    at = field_at(pos_m, scenario)
    if np.abs(op).max() < 1e-6:  # no field: the Jacobian is undefined there
        op = initial_currents(at, force_n, scenario, lower, upper)
    jac = at.current_jacobian(op)[0] / force_scale_n
    return _qp_step(jac, np.asarray(force_n, float) / force_scale_n, op, lower, upper, damping, reg)


def allocate_gauss_newton(
    pos_m: np.ndarray,
    force_n: np.ndarray,
    currents_init_a: np.ndarray,
    scenario,
    lower: np.ndarray,
    upper: np.ndarray,
    force_scale_n: float,
    damping: float,
    reg: float,
    iterations: int,
    tol_n: float,
    restart_tol_n: float = np.inf,
) -> tuple[np.ndarray, float, bool]:
    """Damped Gauss-Newton on F(I) = F_w within the bounds; returns (currents_a, |residual| in N,
    whether it restarted).

    F(I) = J(I) I exactly (homogeneity), so one Jacobian per iterate gives both the residual
    and the next linearization; the fields at `pos_m` are evaluated once for all of them
    (field_at). When the warm start ends with a residual above
    `restart_tol_n`, the solve is repeated from every candidate start and the best is kept.
    """
    want = np.asarray(force_n, float)
    at = field_at(pos_m, scenario)

    want_scaled = want / force_scale_n

    def residual_n(jac: np.ndarray, cur: np.ndarray) -> float:
        err = jac @ cur - want
        return math.sqrt(float(err @ err))  # np.linalg.norm's wrapper costs more than this for D <= 3

    def solve(start: np.ndarray, n_iter: int) -> tuple[np.ndarray, float]:
        cur = start
        jac = at.current_jacobian(cur)[0]
        resid = residual_n(jac, cur)
        for _ in range(max(1, n_iter)):
            if resid <= tol_n:
                break
            cur = _qp_step(jac / force_scale_n, want_scaled, cur, lower, upper, damping, reg)
            jac = at.current_jacobian(cur)[0]
            resid = residual_n(jac, cur)
        return cur, resid

    cur = np.asarray(currents_init_a, float)
    best = solve(cur, iterations) if np.abs(cur).max() >= 1e-6 else (cur, np.inf)
    restarted = best[1] > restart_tol_n
    if restarted:
        # Stuck (or no warm start): try every candidate start, keep the best.
        for d in candidate_starts(scenario):
            trial = solve(initial_currents(at, want, scenario, lower, upper, d), max(iterations, 8))
            if trial[1] < best[1]:
                best = trial
    return best[0], best[1], restarted


class Allocator:
    """The allocation state a controller keeps: the last currents (the next warm start), the last
    force residual, and a throttle on restarts (each costs ~50 solves, so at most one per
    `restart_every` periods: an infeasible wanted force cannot stall the loop)."""

    def __init__(self, scenario, damping: float, reg: float, restart_tol_rel: float, restart_every: int = 10) -> None:
        self.scenario = scenario
        self.lower_a, self.upper_a = current_bounds(scenario)
        self.force_scale_n = float(scenario.net_weight_n)
        self.damping, self.reg = float(damping), float(reg)
        self.restart_tol_n = float(restart_tol_rel) * self.force_scale_n
        self.restart_every = int(restart_every)
        self.reset()

    def reset(self) -> None:
        self.currents_a = np.zeros(self.scenario.n_coils)
        self.residual_n = 0.0
        self._since_restart = self.restart_every

    def solve(self, pos_m: np.ndarray, force_n: np.ndarray, iterations: int, tol_n: float) -> np.ndarray:
        """Currents (C,) for the wanted magnetic force `force_n` (D,) at `pos_m` (D,), warm-started."""
        may_restart = self._since_restart >= self.restart_every
        self.currents_a, self.residual_n, restarted = allocate_gauss_newton(
            pos_m, force_n, self.currents_a, self.scenario, self.lower_a, self.upper_a, self.force_scale_n,
            self.damping, self.reg, iterations, tol_n, self.restart_tol_n if may_restart else np.inf,
        )
        self._since_restart = 0 if restarted else self._since_restart + 1
        return self.currents_a


def handover_scale(adapter, pos_m: np.ndarray, current_a: np.ndarray, scenario) -> float:
    """Start `adapter` (load_adapt.LoadAdapter) on a ball held at `pos_m` by `current_a`: the
    model's force of those currents against the force that holds the ball. With the coils off
    (a lift-off) it starts at 1."""
    cur = np.asarray(current_a, float)
    if np.abs(cur).max(initial=0.0) < 1e-9:
        adapter.reset()
        return adapter.scale
    force = field.magnetic_force(np.asarray(pos_m, float)[None, :], cur[None, :], scenario)[0]
    return adapter.handover_force(force, -static_load_n(scenario))


def currents_to_duty(currents_a: np.ndarray, scenario) -> np.ndarray:
    """Steady-state duty for the wanted currents, d = I R / V (the coil's L lag, ~2 ms, ignored)."""
    duty = np.asarray(currents_a, float) / scenario.amp_per_duty_each
    return np.clip(duty, -scenario.max_duty_each, scenario.max_duty_each)
