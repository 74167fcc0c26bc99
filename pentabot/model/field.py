"""The point-dipole coil field model (SPEC §2): field per ampere, its Jacobian, the ball's
energy U = -k |B| and the analytic force F = -grad U = k J^T B / |B|, net static force,
stiffness, and the hold currents that cancel gravity at a point.

Shapes: pos_m (N, D), currents_a (N, C), centres/axes (C, D). `ForceKernel` is the one
implementation of the force; it works on a component-major (D, N) layout with preallocated
buffers because the batched simulator calls it ~10 times per control step for thousands of
envs. Everything else here is written for clarity.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any
from collections.abc import Sequence

import numpy as np
from numpy.typing import DTypeLike

if TYPE_CHECKING:  # only for annotations: scenario imports this module lazily
    from pentabot.model.scenario import Scenario

_TINY = 1e-30


def field_per_amp(pos_m: np.ndarray, centers_m: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """Dipole kernel b_i(r) = (3 (n_i.u) u - n_i) / |d|^3 per ampere, shape (N, C, D)."""
    d = np.asarray(pos_m, dtype=float)[:, None, :] - centers_m[None, :, :]
    r = np.linalg.norm(d, axis=-1, keepdims=True)
    u = d / r
    nu = np.sum(axes[None] * u, axis=-1, keepdims=True)
    return (3.0 * nu * u - axes[None]) / r**3


def field_jacobian_per_amp(pos_m: np.ndarray, centers_m: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """d b_i / d r per ampere, shape (N, C, D, D), entry [.., a, j] = d b_a / d r_j (symmetric).

    J_aj = 3/r^4 [n_j u_a + n_a u_j + (n.u) delta_aj - 5 (n.u) u_a u_j].
    """
    d = np.asarray(pos_m, dtype=float)[:, None, :] - centers_m[None, :, :]
    r = np.linalg.norm(d, axis=-1)
    u = d / r[..., None]
    n = np.broadcast_to(axes[None], u.shape)
    nu = np.sum(n * u, axis=-1)
    dim = u.shape[-1]
    jac = (
        n[..., None, :] * u[..., :, None]
        + n[..., :, None] * u[..., None, :]
        + nu[..., None, None] * np.eye(dim)
        - 5.0 * nu[..., None, None] * u[..., :, None] * u[..., None, :]
    )
    return 3.0 * jac / r[..., None, None] ** 4


def total_field(pos_m: np.ndarray, currents_a: np.ndarray, scenario: Scenario) -> np.ndarray:
    """B = sum_i I_i b_i(r) (per the lumped constant), shape (N, D)."""
    b = field_per_amp(pos_m, scenario.coil_centers_m, scenario.coil_axes)
    return np.einsum("nc,ncd->nd", np.asarray(currents_a, dtype=float), b)


def potential_energy(pos_m: np.ndarray, currents_a: np.ndarray, scenario: Scenario) -> np.ndarray:
    """The ball's magnetic energy U = -k |B|, in J, shape (N,)."""
    return -scenario.k * np.linalg.norm(total_field(pos_m, currents_a, scenario), axis=-1)


def gravity_potential(pos_m: np.ndarray, scenario: Scenario) -> np.ndarray:
    """Potential of gravity minus buoyancy, (M - rho_f V) g h, in J, shape (N,)."""
    return scenario.net_weight_n * np.asarray(pos_m, dtype=float)[:, -1]


def _sum_axis(x: np.ndarray, axis: int, out: np.ndarray) -> np.ndarray:
    """Sum over a short axis 0 (plain adds, cheaper than ufunc.reduce) or 1 (reduce: faster there)."""
    if axis != 0:
        return np.add.reduce(x, axis=axis, out=out)
    parts = [x[k] for k in range(x.shape[0])]
    if len(parts) == 1:
        np.copyto(out, parts[0])
        return out
    np.add(parts[0], parts[1], out=out)
    for p in parts[2:]:
        out += p
    return out


class ForceKernel:
    """Analytic magnetic force for many balls at once, in a (D, N) component-major layout.

    F_j = 3k/|B| sum_i I_i / r_i^4 [(B.u_i) n_ij + (B.n_i) u_ij + (n_i.u_i) B_j - 5 (n_i.u_i)(B.u_i) u_ij]
    which is k J^T B / |B| with the kernel's Jacobian written out; |B| = 0 gives zero force.
    After `force()`, `r2` (C, N) holds each ball's squared distance to each coil centre.
    """

    def __init__(self, centers_m: np.ndarray, axes: np.ndarray, k: float, n: int, dtype: DTypeLike = np.float64):
        self.k: float | np.ndarray = float(k)  # one value, or one per ball (N,) under domain randomization
        self.dtype: np.dtype[Any] = np.dtype(dtype)
        dim, c = centers_m.shape[1], centers_m.shape[0]
        self.c_t = np.ascontiguousarray(centers_m.T[:, :, None], dtype=self.dtype)  # (D, C, 1)
        self.n_t = np.ascontiguousarray(axes.T[:, :, None], dtype=self.dtype)  # (D, C, 1)
        self.n = n
        z = lambda *s: np.zeros(s, dtype=self.dtype)  # noqa: E731
        self._d, self._u, self._t = z(dim, c, n), z(dim, c, n), z(dim, c, n)
        self.r2, self._inv_r, self._s1, self._s2, self._s3, self._g, self._c = (z(c, n) for _ in range(7))
        self.b, self._bt = z(dim, n), z(dim, n)
        self.b_norm, self._gsum = z(n), z(n)

    def force(self, pos_t: np.ndarray, cur_t: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Write the magnetic force (D, N) for positions (D, N) and currents (C, N) into `out`."""
        d, u, t = self._d, self._u, self._t
        r2, inv_r, s1, s2, s3, g, c = self.r2, self._inv_r, self._s1, self._s2, self._s3, self._g, self._c
        b, bt, bn, gsum, n_t = self.b, self._bt, self.b_norm, self._gsum, self.n_t
        np.subtract(pos_t[:, None, :], self.c_t, out=d)
        np.multiply(d, d, out=t)
        _sum_axis(t, 0, r2)
        np.sqrt(r2, out=inv_r)
        np.reciprocal(inv_r, out=inv_r)
        np.multiply(d, inv_r, out=u)
        np.multiply(u, n_t, out=t)
        _sum_axis(t, 0, s3)  # n.u
        np.multiply(inv_r, inv_r, out=g)
        g *= inv_r
        g *= cur_t  # I / r^3
        np.multiply(u, s3, out=t)
        t *= 3.0
        t -= n_t
        t *= g
        _sum_axis(t, 1, b)  # B (D, N)
        np.multiply(b, b, out=bt)
        _sum_axis(bt, 0, bn)
        np.sqrt(bn, out=bn)
        g *= inv_r  # I / r^4
        np.multiply(u, b[:, None, :], out=t)
        _sum_axis(t, 0, s1)  # B.u
        np.multiply(n_t, b[:, None, :], out=t)
        _sum_axis(t, 0, s2)  # B.n
        np.multiply(s1, s3, out=c)
        c *= -5.0
        c += s2
        c *= g
        s1 *= g
        s3 *= g
        _sum_axis(s3, 0, gsum)
        np.multiply(n_t, s1, out=t)
        np.multiply(u, c, out=d)
        t += d
        _sum_axis(t, 1, out)
        np.multiply(b, gsum, out=bt)
        out += bt
        np.maximum(bn, _TINY, out=bn)
        np.divide(3.0 * self.k, bn, out=bn)
        out *= bn
        return out


def magnetic_force(pos_m: np.ndarray, currents_a: np.ndarray, scenario: Scenario) -> np.ndarray:
    """Analytic magnetic force on the ball, N, shape (N, D)."""
    pos = np.atleast_2d(np.asarray(pos_m, dtype=float))
    cur = np.atleast_2d(np.asarray(currents_a, dtype=float))
    kern = ForceKernel(scenario.coil_centers_m, scenario.coil_axes, scenario.k, pos.shape[0])
    out = np.empty((pos.shape[1], pos.shape[0]))
    kern.force(np.ascontiguousarray(pos.T), np.ascontiguousarray(cur.T), out)
    return out.T.copy()


def static_force_offset(scenario: Scenario) -> np.ndarray:
    """Gravity plus buoyancy on ball and payload, N, shape (D,)."""
    g = np.zeros(scenario.dim)
    g[-1] = -scenario.net_weight_n
    return g


def net_static_force(pos_m: np.ndarray, currents_a: np.ndarray, scenario: Scenario) -> np.ndarray:
    """Magnetic force + gravity + buoyancy, N, shape (N, D) (zero at an equilibrium)."""
    return magnetic_force(pos_m, currents_a, scenario) + static_force_offset(scenario)


def stiffness_batch(pos_m: np.ndarray, currents_a: np.ndarray, scenario: Scenario, h_m: float = 1e-6) -> np.ndarray:
    """Jacobian d F_net / d r, N/m, shape (N, D, D), by central differences of the analytic force.

    An equilibrium is stable in open loop only if every eigenvalue is negative; Earnshaw says
    one is always >= 0 for a static field.
    """
    pos = np.atleast_2d(np.asarray(pos_m, dtype=float))
    cur = np.atleast_2d(np.asarray(currents_a, dtype=float))
    n, dim = pos.shape
    jac = np.empty((n, dim, dim))
    for j in range(dim):
        step = np.zeros(dim)
        step[j] = h_m
        jac[:, :, j] = (magnetic_force(pos + step, cur, scenario) - magnetic_force(pos - step, cur, scenario)) / (
            2 * h_m
        )
    return 0.5 * (jac + np.swapaxes(jac, 1, 2))  # F is a gradient: the exact Jacobian is symmetric


def stiffness(pos_m: np.ndarray, currents_a: np.ndarray, scenario: Scenario) -> np.ndarray:
    """Jacobian of the net force at one point, N/m, shape (D, D)."""
    return stiffness_batch(np.asarray(pos_m)[None], np.asarray(currents_a)[None], scenario)[0]


def force_current_jacobian(pos_m: np.ndarray, currents_a: np.ndarray, scenario: Scenario) -> np.ndarray:
    """d F_mag / d I, N/A, shape (N, D, C) (analytic; F is homogeneous of degree 1 in I)."""
    pos = np.atleast_2d(np.asarray(pos_m, dtype=float))
    cur = np.atleast_2d(np.asarray(currents_a, dtype=float))
    b = field_per_amp(pos, scenario.coil_centers_m, scenario.coil_axes)  # (N, C, D)
    jb = field_jacobian_per_amp(pos, scenario.coil_centers_m, scenario.coil_axes)  # (N, C, D, D)
    big_b = np.einsum("nc,ncd->nd", cur, b)
    big_j = np.einsum("nc,ncaj->naj", cur, jb)
    bn = np.maximum(np.linalg.norm(big_b, axis=-1), _TINY)
    jtb = np.einsum("naj,na->nj", big_j, big_b)  # (N, D)
    term1 = np.einsum("ncaj,na->njc", jb, big_b) + np.einsum("naj,nca->njc", big_j, b)
    bb = np.einsum("nd,ncd->nc", big_b, b)
    return scenario.k * (term1 / bn[:, None, None] - jtb[:, :, None] * bb[:, None, :] / bn[:, None, None] ** 3)


def hold_currents(
    pos_m: np.ndarray,
    scenario: Scenario,
    limit_a: float | None = None,
    starts: Sequence[np.ndarray] | None = None,
    iters: int = 40,
) -> tuple[np.ndarray, np.ndarray]:
    """Currents (N, C) within +-limit_a that make the net static force vanish at each point.

    Projected Levenberg-Marquardt on F_mag(r; I) = -(gravity + buoyancy), from a few starts
    (default: the scenario's polarity at 25 % and 50 % of the limit, and all coils positive);
    the best per point is kept. Returns (currents, residual |F_net| / net weight) per point.
    With more coils than axes (3D) the solution is one of many (near the start).
    """
    pos = np.atleast_2d(np.asarray(pos_m, dtype=float))
    n, c = pos.shape[0], scenario.n_coils
    lim = scenario.current_limit_a if limit_a is None else float(limit_a)
    if starts is None:
        starts = [scenario.polarity * 0.25 * lim, scenario.polarity * 0.5 * lim, np.full(c, 0.25 * lim)]
    want = -static_force_offset(scenario)
    weight = scenario.net_weight_n
    best_i = np.zeros((n, c))
    best_r = np.full(n, np.inf)
    for start in starts:
        cur = np.broadcast_to(np.asarray(start, dtype=float), (n, c)).copy()
        for _ in range(iters):
            resid = magnetic_force(pos, cur, scenario) - want
            jac = force_current_jacobian(pos, cur, scenario)  # (N, D, C)
            jtj = np.einsum("ndc,nde->nce", jac, jac)
            lam = 1e-6 * np.trace(jtj, axis1=1, axis2=2) / c + 1e-18
            jtj += lam[:, None, None] * np.eye(c)
            step = np.linalg.solve(jtj, np.einsum("ndc,nd->nc", jac, resid)[..., None])[..., 0]
            cur = np.clip(cur - step, -lim, lim)
        rel = np.linalg.norm(magnetic_force(pos, cur, scenario) - want, axis=-1) / weight
        better = rel < best_r
        best_i[better], best_r[better] = cur[better], rel[better]
    return best_i, best_r


class HoldCurrentTable:
    """Hold currents on a grid over the workspace, multilinearly interpolated: a fast start
    for resets (thousands per second) instead of a fresh solve. `lookup(pos)` then
    optionally refines with a few Levenberg-Marquardt steps of `hold_currents`."""

    def __init__(self, scenario: Scenario, points_per_axis: int | None = None, margin: float = 1.0):
        self.scenario = scenario
        n = points_per_axis or (13 if scenario.dim == 2 else 7)
        half = scenario.workspace_half_m * margin
        self.axes_m = [np.linspace(c - h, c + h, n) for c, h in zip(scenario.workspace_center_m, half, strict=True)]
        grid = np.stack(np.meshgrid(*self.axes_m, indexing="ij"), axis=-1).reshape(-1, scenario.dim)
        # Continuation: solve the centre first, then start every grid point from the centre's
        # solution, so neighbouring points land on the same branch (3D has many solutions).
        centre_i, _ = hold_currents(scenario.workspace_center_m[None], scenario)
        cur, self.residual = hold_currents(grid, scenario, starts=[centre_i[0]])
        self.table = cur.reshape(*(n,) * scenario.dim, scenario.n_coils)

    def lookup(self, pos_m: np.ndarray, refine_iters: int = 0) -> np.ndarray:
        """Hold currents (N, C) at positions (N, D) (clamped to the grid)."""
        pos = np.atleast_2d(np.asarray(pos_m, dtype=float))
        n_pts, dim = pos.shape
        idx0, frac = [], []
        for a in range(dim):
            ax = self.axes_m[a]
            t = np.clip((pos[:, a] - ax[0]) / (ax[1] - ax[0]), 0.0, len(ax) - 1 - 1e-9)
            i = np.floor(t).astype(int)
            idx0.append(i)
            frac.append(t - i)
        out = np.zeros((n_pts, self.scenario.n_coils))
        for corner in range(2**dim):
            w = np.ones(n_pts)
            index = []
            for a in range(dim):
                bit = (corner >> a) & 1
                w *= frac[a] if bit else 1.0 - frac[a]
                index.append(idx0[a] + bit)
            out += w[:, None] * self.table[tuple(index)]
        if refine_iters:
            out, _ = hold_currents(pos, self.scenario, starts=[out], iters=refine_iters)
        return out


def hold_current_table(scenario: Scenario) -> HoldCurrentTable:
    """The scenario's HoldCurrentTable, built once per Scenario object and cached on it."""
    table = scenario.__dict__.get("_hold_table")
    if table is None:
        table = HoldCurrentTable(scenario)
        object.__setattr__(scenario, "_hold_table", table)
    return table
