"""The coil field model (SPEC §2): field per ampere, its Jacobian, the ball's energy
U = -k |B| and the analytic force F = -grad U = k J^T B / |B|, net static force, stiffness,
and the hold currents that cancel gravity at a point.

Each coil's field per ampere is an axial multipole series (pentabot.model.coil_field)

    b_i(r) = A_i u_i - Bc_i n_i,   A = sum_l c_l r^-(l+2) alpha_l(s),  Bc = sum_l c_l r^-(l+2) P_l'(s)

with alpha_l = (l+1) P_l + s P_l', s = n_i.u_i and coefficients `coef` (C, L) for the orders
coil_field.MULTIPOLE_ORDERS. The point dipole (the fast default) is c = (1, 0, 0), for which
b_i = (3 (n_i.u) u - n_i) / |d|^3; the finite coil adds its octupole and l = 5 terms. A
coil's gain (`[[coils]] k_scale`) multiplies its whole row. `Scenario.field_coef` gives the
rows; every function here takes them, so the model exists once.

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
from numpy.polynomial import legendre as _legendre

from pentabot.model.coil_field import MULTIPOLE_ORDERS

if TYPE_CHECKING:  # only for annotations: scenario imports this module lazily
    from pentabot.model.scenario import Scenario

_TINY = 1e-30


def _order_polys() -> list[tuple[int, np.polynomial.Polynomial, np.polynomial.Polynomial]]:
    """(l, alpha_l, beta_l = P_l') as power-series polynomials in s, per order."""
    out = []
    s = np.polynomial.Polynomial([0.0, 1.0])
    for order in MULTIPOLE_ORDERS:
        p = _legendre.Legendre.basis(order).convert(kind=np.polynomial.Polynomial)
        dp = p.deriv()
        out.append((order, (order + 1) * p + s * dp, dp))
    return out


_POLYS = _order_polys()
# The same polynomials as coefficient arrays (alpha, beta, alpha', beta'), evaluated by _polyval:
# Polynomial.__call__ maps its domain and builds the derivative anew on every call, which was
# most of the cost of one force Jacobian (the model-based controller solves several per period).
_POLY_COEFS = [(order, alpha.coef, beta.coef, alpha.deriv().coef, beta.deriv().coef)
               for order, alpha, beta in _POLYS]


def _series_blocks() -> list[tuple[int, np.ndarray]]:
    """Per order l, ForceKernel's (6, l + 1) block: the power-series coefficients of the six
    per-coil sums (A, Bc, X, A_s, Y, Bc_s) per rho_l. Constants: computed once here, not per
    kernel (a kernel is built per `magnetic_force` call, ~200 times per `hold_currents`, where
    these polynomial operations were most of its ~0.6 s)."""
    out = []
    s_poly = np.polynomial.Polynomial([0.0, 1.0])
    for order, alpha, beta in _POLYS:
        x_poly = -(order + 3) * alpha - s_poly * alpha.deriv()  # r A_r - s A_s - A per rho_l
        y_poly = -(order + 2) * beta - s_poly * beta.deriv()  # r Bc_r - s Bc_s per rho_l
        polys = (alpha, beta, x_poly, alpha.deriv(), y_poly, beta.deriv())  # the order of ForceKernel._acc
        powers = order + 1
        block = np.zeros((6, powers))
        for row, poly in enumerate(polys):
            coef = poly.coef[:powers]
            block[row, :len(coef)] = coef
        block.setflags(write=False)
        out.append((order, block))
    return out


_SERIES_BLOCKS = _series_blocks()


def _polyval(c: np.ndarray, x: np.ndarray) -> np.ndarray:
    """sum_k c[k] x^k by Horner's rule, as numpy.polynomial.polynomial.polyval (the same bits)."""
    c0 = c[-1] + x * 0
    for i in range(2, len(c) + 1):
        c0 = c[-i] + c0 * x
    return c0
_MATMUL_COLUMNS = 4096  # ForceKernel's series product per call of BLAS (see _force_series)


def dipole_coef(n_coils: int) -> np.ndarray:
    """Coefficient rows (C, L) of unit point dipoles."""
    coef = np.zeros((n_coils, len(MULTIPOLE_ORDERS)))
    coef[:, 0] = 1.0
    return coef


def _geometry(pos_m: np.ndarray, centers_m: np.ndarray, axes: np.ndarray):
    # ufunc reductions, not linalg.norm / np.sum: their wrappers cost more than the arithmetic
    # for one ball, and a controller evaluates this every period
    d = np.asarray(pos_m, dtype=float)[:, None, :] - centers_m[None, :, :]
    r = np.sqrt(np.add.reduce(d * d, axis=-1))
    u = d / r[..., None]
    s = np.add.reduce(axes[None] * u, axis=-1)
    return r, u, s


def _radial_terms(r: np.ndarray, s: np.ndarray, coef: np.ndarray | None, derivatives: bool = False) -> np.ndarray:
    """A, Bc (N, C) and, with `derivatives`, dA/dr, dA/ds, dBc/dr, dBc/ds."""
    rows = np.asarray(coef if coef is not None else dipole_coef(r.shape[1]), float)
    parts = np.zeros((6,) + r.shape)
    for j, (order, alpha, beta, d_alpha, d_beta) in enumerate(_POLY_COEFS):
        c = rows[:, j]
        if not c.any():
            continue
        rho = c[None, :] * r ** -(order + 2)
        a_val, b_val = _polyval(alpha, s), _polyval(beta, s)
        parts[0] += rho * a_val
        parts[1] += rho * b_val
        if derivatives:
            parts[2] -= (order + 2) * rho * a_val / r
            parts[3] += rho * _polyval(d_alpha, s)
            parts[4] -= (order + 2) * rho * b_val / r
            parts[5] += rho * _polyval(d_beta, s)
    return parts


def field_per_amp(pos_m: np.ndarray, centers_m: np.ndarray, axes: np.ndarray,
                  coef: np.ndarray | None = None) -> np.ndarray:
    """Kernel b_i(r) per ampere, shape (N, C, D); `coef` (C, L) the series (default: unit dipoles)."""
    r, u, s = _geometry(pos_m, centers_m, axes)
    a, bc = _radial_terms(r, s, coef)[:2]
    return a[..., None] * u - bc[..., None] * axes[None]


def field_jacobian_per_amp(pos_m: np.ndarray, centers_m: np.ndarray, axes: np.ndarray,
                           coef: np.ndarray | None = None) -> np.ndarray:
    """d b_i / d r per ampere, shape (N, C, D, D), entry [.., a, j] = d b_a / d r_j (symmetric).

    With dA/dr_j = A_r u_j + A_s (n_j - s u_j) / r and du_a/dr_j = (delta_aj - u_a u_j) / r:
    J_aj = dA/dr_j u_a + A (delta_aj - u_a u_j) / r - dBc/dr_j n_a.
    """
    return _field_and_jacobian(pos_m, centers_m, axes, coef)[1]


def _field_and_jacobian(pos_m: np.ndarray, centers_m: np.ndarray, axes: np.ndarray,
                        coef: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """field_per_amp and field_jacobian_per_amp from one geometry and one series evaluation."""
    r, u, s = _geometry(pos_m, centers_m, axes)
    a, bc, a_r, a_s, b_r, b_s = _radial_terms(r, s, coef, derivatives=True)
    field = a[..., None] * u - bc[..., None] * axes[None]
    n = axes  # (C, D), broadcast against the points
    dim = u.shape[-1]
    tang = (n - s[..., None] * u) / r[..., None]
    grad_a = a_r[..., None] * u + a_s[..., None] * tang
    grad_b = b_r[..., None] * u + b_s[..., None] * tang
    eye = np.eye(dim)
    return field, (u[..., :, None] * grad_a[..., None, :]
                   + (a / r)[..., None, None] * (eye - u[..., :, None] * u[..., None, :])
                   - n[..., :, None] * grad_b[..., None, :])


# An order of the series is kept where it changes some coil-sum field in the workspace by more
# than this (relative): in 2D the finite coil's l = 5 term stays below 0.35 % and is dropped, which
# keeps the batched env fast; in 3D (57 mm from the central coil) it reaches 0.8 % and stays.
SERIES_TOLERANCE = 0.005


def truncate_series(coef: np.ndarray, centers_m: np.ndarray, axes: np.ndarray, points_m: np.ndarray,
                    tol: float = SERIES_TOLERANCE) -> np.ndarray:
    """`coef` (C, L) with its highest orders (l >= 5) zeroed while each changes no coil's field at
    `points_m` (P, D) by more than `tol` relative to the whole series there."""
    out = np.array(coef, dtype=float)
    full = field_per_amp(points_m, centers_m, axes, out)
    norm = np.maximum(np.linalg.norm(full, axis=-1), _TINY)
    for j in range(out.shape[1] - 1, 1, -1):
        trial = out.copy()
        trial[:, j] = 0.0
        change = np.linalg.norm(full - field_per_amp(points_m, centers_m, axes, trial), axis=-1) / norm
        if change.max() >= tol:
            break
        out = trial
    return out


def total_field(pos_m: np.ndarray, currents_a: np.ndarray, scenario: Scenario) -> np.ndarray:
    """B = sum_i I_i b_i(r) (per the lumped constant), shape (N, D)."""
    b = field_per_amp(pos_m, scenario.coil_centers_m, scenario.coil_axes, scenario.field_coef)
    return np.einsum("nc,ncd->nd", np.asarray(currents_a, dtype=float), b)


def field_cancellation(pos_m: np.ndarray, currents_a: np.ndarray, scenario: Scenario) -> np.ndarray:
    """|sum_i I_i b_i| / sum_i |I_i b_i| at each point (N,): 1 where the coils' fields add, 0 where
    they cancel. Near 0 the field is nearly null: the ball's moment no longer follows it (the
    model F = k grad|B| assumes a saturated, aligned ball) and a hold there is not physical."""
    b = field_per_amp(pos_m, scenario.coil_centers_m, scenario.coil_axes, scenario.field_coef)
    parts = np.asarray(currents_a, dtype=float)[..., None] * b
    total = np.linalg.norm(parts.sum(axis=1), axis=-1)
    return total / np.maximum(np.linalg.norm(parts, axis=-1).sum(axis=1), _TINY)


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

    F = k J^T B / |B| with, per coil, b = A u - Bc n (see the module docstring):
    (J^T B)_j = sum_i I_i / r_i [cu_i u_ij + cn_i n_ij + A_i B_j] with
    cu = (B.u) X - (B.n) Y, X = r A_r - s A_s - A, Y = r Bc_r - s Bc_s, cn = (B.u) A_s - (B.n) Bc_s.
    For unit dipoles this is 3k/|B| sum_i I_i / r_i^4 [(B.u_i) n_ij + (B.n_i) u_ij + (n_i.u_i) B_j
    - 5 (n_i.u_i)(B.u_i) u_ij], the fast path. |B| = 0 gives zero force.
    `coef` (C, L): the coils' series rows (default unit dipoles; a dipole row with a gain other
    than 1 keeps the fast path). `k` may be set to an (N,) array (per-env randomization) and
    `gain_t` to a (C, N) array of per-env coil gains.
    After `force()`, `r2` (C, N) holds each ball's squared distance to each coil centre.
    """

    def __init__(self, centers_m: np.ndarray, axes: np.ndarray, k: float, n: int, dtype: DTypeLike = np.float64,
                 coef: np.ndarray | None = None):
        self.k: float | np.ndarray = float(k)  # one value, or one per ball (N,) under domain randomization
        self.dtype: np.dtype[Any] = np.dtype(dtype)
        dim, c = centers_m.shape[1], centers_m.shape[0]
        rows = dipole_coef(c) if coef is None else np.asarray(coef, float)
        self.c_t = np.ascontiguousarray(centers_m.T[:, :, None], dtype=self.dtype)  # (D, C, 1)
        self.n_t = np.ascontiguousarray(axes.T[:, :, None], dtype=self.dtype)  # (D, C, 1)
        gain = rows[:, 0]
        self.gain_t = None if np.allclose(gain, 1.0) else gain[:, None].astype(self.dtype)
        # Higher orders with any non-zero coefficient, relative to the dipole term of each coil.
        # The series as a matrix product: each of the six per-coil sums (A, Bc, X, A_s, Y, Bc_s)
        # is sum_l rho_l poly_l(s), i.e. a fixed combination of the basis rows rho_l s^k; one
        # (6, K) @ (K, C N) product replaces ~30 small array operations per call.
        self._orders = []   # (order, rel (C, 1) or None for the dipole, first basis row, powers)
        cols: list[np.ndarray] = []
        for j, (order, block) in enumerate(_SERIES_BLOCKS):
            if j > 0 and not np.any(rows[:, j]):
                continue
            rel = None if j == 0 else (rows[:, j] / np.where(gain != 0, gain, 1.0))[:, None].astype(self.dtype)
            self._orders.append((order, rel, sum(c.shape[1] for c in cols), block.shape[1]))
            cols.append(block)
        self._orders = self._orders if len(self._orders) > 1 else []
        self._coefmat = np.ascontiguousarray(np.concatenate(cols, axis=1), dtype=self.dtype)  # (6, K)
        self.n = n
        z = lambda *s: np.zeros(s, dtype=self.dtype)  # noqa: E731
        self._d, self._u, self._t = z(dim, c, n), z(dim, c, n), z(dim, c, n)
        self.r2, self._inv_r, self._s1, self._s2, self._s3, self._g, self._c = (z(c, n) for _ in range(7))
        self.b, self._bt = z(dim, n), z(dim, n)
        self.b_norm, self._gsum = z(n), z(n)
        if self._orders:
            self._basis = z(self._coefmat.shape[1], c, n)
            self._acc_all = z(6, c, n)
            self._acc = list(self._acc_all)  # A, Bc, X, A_s, Y, Bc_s (views)
            self._w, self._rho = z(c, n), z(c, n)

    def set_geometry(self, centers_m: np.ndarray, axes: np.ndarray) -> None:
        """Per-env coil centres and unit axes, (N, C, D) each (domain randomization: coil position and tilt)."""
        self.c_t = np.ascontiguousarray(np.transpose(centers_m, (2, 1, 0)), dtype=self.dtype)  # (D, C, N)
        self.n_t = np.ascontiguousarray(np.transpose(axes, (2, 1, 0)), dtype=self.dtype)

    def _geometry(self, pos_t: np.ndarray) -> None:
        """Per coil: d = r - c (D, C, N), r2, 1/r (in _inv_r), u = d / r and n.u (in _s3)."""
        d, u, t = self._d, self._u, self._t
        np.subtract(pos_t[:, None, :], self.c_t, out=d)
        np.multiply(d, d, out=t)
        _sum_axis(t, 0, self.r2)
        np.sqrt(self.r2, out=self._inv_r)
        np.reciprocal(self._inv_r, out=self._inv_r)
        np.multiply(d, self._inv_r, out=u)
        np.multiply(u, self.n_t, out=t)
        _sum_axis(t, 0, self._s3)

    def force(self, pos_t: np.ndarray, cur_t: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Write the magnetic force (D, N) for positions (D, N) and currents (C, N) into `out`."""
        if self._orders:
            return self._force_series(pos_t, cur_t, out)
        u, t = self._u, self._t
        inv_r, s1, s2, s3, g, c = self._inv_r, self._s1, self._s2, self._s3, self._g, self._c
        b, bt, bn, gsum, n_t = self.b, self._bt, self.b_norm, self._gsum, self.n_t
        self._geometry(pos_t)  # d, r2, 1/r, u, n.u (in s3)
        np.multiply(inv_r, inv_r, out=g)
        g *= inv_r
        g *= cur_t  # I / r^3
        if self.gain_t is not None:
            g *= self.gain_t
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
        return self._assemble(s1, c, 3.0, out)

    def _assemble(self, along_n: np.ndarray, along_u: np.ndarray, scale: float, out: np.ndarray) -> np.ndarray:
        """out = scale k / |B| [sum_i (along_n_i n_i + along_u_i u_i) + gsum B]: the force from its
        per-coil components along n and u and the summed coefficient of B (in self._gsum)."""
        t, d, b, bt, bn = self._t, self._d, self.b, self._bt, self.b_norm
        np.multiply(self.n_t, along_n, out=t)
        np.multiply(self._u, along_u, out=d)
        t += d
        _sum_axis(t, 1, out)
        np.multiply(b, self._gsum, out=bt)
        out += bt
        np.maximum(bn, _TINY, out=bn)
        np.divide(scale * self.k, bn, out=bn)
        out *= bn
        return out

    def _force_series(self, pos_t: np.ndarray, cur_t: np.ndarray, out: np.ndarray) -> np.ndarray:
        # Per coil: A, Bc, A_s, Bc_s and X = r A_r - s A_s - A, Y = r Bc_r - s Bc_s, each a sum
        # over the orders of rho_l = c_l I / r^(l+2) times a polynomial in s: the basis rows
        # rho_l s^k times the coefficient matrix (see __init__).
        d, u, t = self._d, self._u, self._t
        r2, q, s, w, rho, basis = self.r2, self._inv_r, self._s3, self._w, self._rho, self._basis
        a, bc, x, a_s, y, b_s = self._acc
        ub, nb, cu = self._s1, self._s2, self._c
        b, bt, bn, gsum, n_t = self.b, self._bt, self.b_norm, self._gsum, self.n_t
        self._geometry(pos_t)  # d, r2, q = 1/r, u, s = n.u
        np.divide(1.0, r2, out=w)  # 1/r^2
        np.multiply(w, q, out=rho)
        rho *= cur_t  # I / r^3 (times the coil gain)
        if self.gain_t is not None:
            rho *= self.gain_t
        prev = 1
        for order, rel, first, powers in self._orders:
            for _ in range(0, order - prev, 2):
                rho *= w  # I / r^(l+2)
            prev = order
            if rel is None:
                np.copyto(basis[first], rho)
            else:
                np.multiply(rho, rel, out=basis[first])  # rho_l = c_l I / r^(l+2)
            for k in range(1, powers):
                np.multiply(basis[first + k - 1], s, out=basis[first + k])
        flat_b, flat_acc = basis.reshape(self._coefmat.shape[1], -1), self._acc_all.reshape(6, -1)
        # in column blocks: one large product goes multi-threaded in BLAS, which on a busy
        # machine costs 100x more than these small single-threaded ones
        for j in range(0, flat_b.shape[1], _MATMUL_COLUMNS):
            np.matmul(self._coefmat, flat_b[:, j:j + _MATMUL_COLUMNS], out=flat_acc[:, j:j + _MATMUL_COLUMNS])
        # B = sum_i (A u - Bc n)
        np.multiply(u, a, out=t)
        np.multiply(n_t, bc, out=d)
        t -= d
        _sum_axis(t, 1, b)
        np.multiply(b, b, out=bt)
        _sum_axis(bt, 0, bn)
        np.sqrt(bn, out=bn)
        np.multiply(u, b[:, None, :], out=t)
        _sum_axis(t, 0, ub)
        np.multiply(n_t, b[:, None, :], out=t)
        _sum_axis(t, 0, nb)
        # (J^T B)_j = sum_i q_i [(ub X - nb Y) u_j + (ub A_s - nb Bc_s) n_j + A B_j]; q folded in below
        np.multiply(x, ub, out=cu)
        y *= nb
        cu -= y
        cu *= q
        a_s *= ub
        b_s *= nb
        a_s -= b_s
        a_s *= q
        a *= q
        _sum_axis(a, 0, gsum)
        return self._assemble(a_s, cu, 1.0, out)


def magnetic_force(pos_m: np.ndarray, currents_a: np.ndarray, scenario: Scenario) -> np.ndarray:
    """Analytic magnetic force on the ball, N, shape (N, D)."""
    pos = np.atleast_2d(np.asarray(pos_m, dtype=float))
    cur = np.atleast_2d(np.asarray(currents_a, dtype=float))
    kern = ForceKernel(scenario.coil_centers_m, scenario.coil_axes, scenario.k, pos.shape[0], coef=scenario.field_coef)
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


class CoilFieldAt:
    """The coils' fields per ampere b_i (N, C, D) and their spatial Jacobians db_i/dr (N, C, D, D)
    at fixed points: all of the force's current Jacobian that does not depend on the currents,
    from one geometry and one series evaluation.

    `current_jacobian(I)` is then a few small matrix products per call. A controller solves
    several linearizations per period at one ball position (Gauss-Newton iterates, restart
    candidates): it evaluates the field there once and reuses it, instead of repeating the
    geometry and the series for every iterate (~5 times per period). `force_current_jacobian`
    is this class at one set of currents, so the batched and the one-ball paths are one code.
    """

    def __init__(self, pos_m: np.ndarray, scenario: Scenario) -> None:
        self.pos_m = np.atleast_2d(np.asarray(pos_m, dtype=float))
        self.k = scenario.k
        # b (N, C, D) and jb (N, C, D, D) from one evaluation of the series
        self.b, self.jb = _field_and_jacobian(self.pos_m, scenario.coil_centers_m, scenario.coil_axes,
                                              scenario.field_coef)
        n, c, d = self.b.shape
        self._jb_flat = self.jb.reshape(n, c, d * d)  # for B's Jacobian as one product

    def current_jacobian(self, currents_a: np.ndarray) -> np.ndarray:
        """d F_mag / d I, N/A, shape (N, D, C), about `currents_a` (N, C) (or (C,) for every point).

        F = k J^T B / |B| with B = sum_i I_i b_i, J = dB/dr = sum_i I_i jb_i, so
        dF/dI_c = k [(jb_c^T B + J^T b_c) / |B| - J^T B (B.b_c) / |B|^3] (matrix products, not
        einsum: einsum's per-call parsing cost more than the arithmetic for one ball).
        """
        b, n = self.b, self.b.shape[0]
        dim = b.shape[2]
        cur = np.asarray(currents_a, dtype=float)
        cur = cur[None, None, :] if cur.ndim == 1 else cur[:, None, :]  # (N or 1, 1, C)
        row_b = cur @ b  # (N, 1, D): B
        big_j = (cur @ self._jb_flat).reshape(n, dim, dim)  # (N, D, D), [a, j] = dB_a / dr_j
        col_b = np.swapaxes(row_b, 1, 2)  # (N, D, 1)
        inv_bn = 1.0 / np.sqrt(np.maximum(row_b @ col_b, _TINY * _TINY))  # (N, 1, 1): 1 / |B|
        jtb = row_b @ big_j  # (N, 1, D): (J^T B)_j
        # term1[n, c, j] = sum_a B_a jb[c, a, j] + sum_a b[c, a] J[a, j]
        term1 = (row_b[:, None, :, :] @ self.jb)[:, :, 0, :] + b @ big_j  # (N, C, D)
        bb = b @ col_b  # (N, C, 1): B.b_c
        out = (term1 - bb * jtb * (inv_bn * inv_bn)) * (self.k * inv_bn)
        return np.swapaxes(out, 1, 2)


def force_current_jacobian(pos_m: np.ndarray, currents_a: np.ndarray, scenario: Scenario) -> np.ndarray:
    """d F_mag / d I, N/A, shape (N, D, C) (analytic; F is homogeneous of degree 1 in I)."""
    cur = np.atleast_2d(np.asarray(currents_a, dtype=float))
    return CoilFieldAt(pos_m, scenario).current_jacobian(cur)


def hold_bounds(scenario: Scenario, limit_a: float | None = None,
                use_polarity: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Per-coil current bounds (lower_a, upper_a) of a hold: within +-limit, and with
    `use_polarity` each coil on its preferred sign (SPEC §3: the ball never flips)."""
    lim = scenario.current_limit_a if limit_a is None else float(limit_a)
    pol = np.asarray(scenario.polarity, float)
    if not use_polarity:
        return np.full(pol.shape, -lim), np.full(pol.shape, lim)
    return np.where(pol > 0, 0.0, -lim), np.where(pol > 0, lim, 0.0)


def _lm_steps(pos: np.ndarray, cur: np.ndarray, want: np.ndarray, scenario: Scenario, lower: np.ndarray,
              upper: np.ndarray, iters: int) -> np.ndarray:
    """Levenberg-Marquardt on F_mag(r; I) = want within the bounds (finds a hold near `cur`).

    A coil whose bounds keep it on one sign (lower = 0 or upper = 0) is solved for in x with
    I = sign x^2, so the bound is never active and the search cannot stall on it (a clipped
    step can switch the field off: no force, no Jacobian). The damping adapts per point and
    a step is taken only where it lowers the residual."""
    n, c = cur.shape
    sign = np.where(lower >= 0, 1.0, np.where(upper <= 0, -1.0, 0.0))  # 0: both signs allowed
    signed = sign != 0
    x = np.where(signed, np.sqrt(np.abs(cur)), cur)
    x = np.where(signed & (x < 1e-3), 1e-3, x)

    def currents(x_: np.ndarray) -> np.ndarray:
        return np.clip(np.where(signed, sign * x_ * x_, x_), lower, upper)

    cur = currents(x)
    resid = magnetic_force(pos, cur, scenario) - want
    err = np.linalg.norm(resid, axis=-1)
    mu = np.full(n, 1e-6)
    for _ in range(iters):
        jac = force_current_jacobian(pos, cur, scenario) * np.where(signed, 2.0 * sign * x, 1.0)[:, None, :]
        jtj = np.einsum("ndc,nde->nce", jac, jac)
        lam = mu * np.trace(jtj, axis1=1, axis2=2) / c + 1e-18
        jtj += lam[:, None, None] * np.eye(c)
        step = np.linalg.solve(jtj, np.einsum("ndc,nd->nc", jac, resid)[..., None])[..., 0]
        x_trial = x - step
        trial = currents(x_trial)
        t_resid = magnetic_force(pos, trial, scenario) - want
        t_err = np.linalg.norm(t_resid, axis=-1)
        ok = t_err < err
        x[ok], cur[ok], resid[ok], err[ok] = x_trial[ok], trial[ok], t_resid[ok], t_err[ok]
        mu = np.where(ok, np.maximum(mu / 5.0, 1e-9), mu * 10.0)
    return cur


def _relative_residual(pos: np.ndarray, cur: np.ndarray, want: np.ndarray, scenario: Scenario) -> np.ndarray:
    return np.linalg.norm(magnetic_force(pos, cur, scenario) - want, axis=-1) / scenario.net_weight_n


def _power_descent(pos: np.ndarray, cur: np.ndarray, want: np.ndarray, scenario: Scenario, lower: np.ndarray,
                   upper: np.ndarray, iters: int) -> np.ndarray:
    """Lower sum I^2 along the set of holds: a trial step against the part of I that the force
    does not see (I projected on the null space of J = dF/dI, the hold set's tangent), back onto
    the hold set with LM steps, kept only where it is still a hold and uses less power."""
    power = np.sum(cur**2, axis=1)
    eye = np.eye(pos.shape[1])
    for _ in range(iters):
        jac = force_current_jacobian(pos, cur, scenario)
        gram = np.einsum("ndc,nec->nde", jac, jac)
        gram += (1e-12 * np.trace(gram, axis1=1, axis2=2) + 1e-30)[:, None, None] * eye
        row = np.einsum("ndc,nd->nc", jac, np.linalg.solve(gram, np.einsum("ndc,nc->nd", jac, cur)[..., None])[..., 0])
        trial = _lm_steps(pos, np.clip(cur - 0.7 * (cur - row), lower, upper), want, scenario, lower, upper, 8)
        trial_power = np.sum(trial**2, axis=1)
        ok = (_relative_residual(pos, trial, want, scenario) < 1e-8) & (trial_power < power)
        if not ok.any():
            break
        cur[ok], power[ok] = trial[ok], trial_power[ok]
    return cur


def hold_currents(
    pos_m: np.ndarray,
    scenario: Scenario,
    limit_a: float | None = None,
    starts: Sequence[np.ndarray] | None = None,
    iters: int = 40,
    use_polarity: bool = True,
    near_a: np.ndarray | None = None,
    descend: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """The minimum-power currents (N, C) within the bounds (`hold_bounds`) that make the net
    static force vanish at each point. Returns (currents, residual |F_net| / net weight).

    With more coils than axes (3D) there are many holds; the one with the least sum of I^2
    (the least coil heating) is wanted. From each start, Levenberg-Marquardt within the bounds
    onto a hold; per point, holds with a residual below 1e-6 compete on power (without one,
    the smallest residual wins); with more coils than axes the winner then descends in power
    along the holds (`_power_descent`). Starts (default): all coils on their signs at 5, 25 and
    50 % of the limit and each coil alone at 25 %. With `near_a` (N, C) the hold closest to it
    wins instead (continuation along a branch: HoldCurrentTable).
    """
    pos = np.atleast_2d(np.asarray(pos_m, dtype=float))
    n, c = pos.shape[0], scenario.n_coils
    lim = scenario.current_limit_a if limit_a is None else float(limit_a)
    lower, upper = hold_bounds(scenario, lim, use_polarity)
    pol = np.asarray(scenario.polarity, float)
    redundant = c > scenario.dim
    if starts is None:
        starts = [pol * f * lim for f in (0.05, 0.25, 0.5)] + [np.where(np.arange(c) == i, pol * 0.25 * lim, 0.0)
                                                               for i in range(c)]

    want = -static_force_offset(scenario)
    best_i = np.zeros((n, c))
    best_r = np.full(n, np.inf)
    best_p = np.full(n, np.inf)
    for start in starts:
        cur = np.clip(np.broadcast_to(np.asarray(start, dtype=float), (n, c)), lower, upper)
        cur = _lm_steps(pos, cur, want, scenario, lower, upper, iters)
        rel = _relative_residual(pos, cur, want, scenario)
        power = np.sum(cur**2, axis=1) if near_a is None else np.sum((cur - near_a) ** 2, axis=1)
        good, best_good = rel < 1e-6, best_r < 1e-6
        better = np.where(good & best_good, power < best_p * (1 - 1e-9), rel < best_r)
        best_i[better], best_r[better], best_p[better] = cur[better], rel[better], power[better]
    if redundant and descend:
        best_i = _power_descent(pos, best_i, want, scenario, lower, upper, max(iters // 4, 2))
        best_r = _relative_residual(pos, best_i, want, scenario)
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
        # A smooth branch, not the minimum-power holds: in 3D the least-power coil set switches
        # across the workspace (central coil alone on the axis, outer coils off it), which no
        # grid interpolates. Continuation as before: the centre's hold from the polarity starts
        # (either sign allowed), then every grid point by LM from it. The table only gives
        # reset states near an equilibrium; hold_currents gives the minimum-power hold.
        lim, pol = scenario.current_limit_a, scenario.polarity
        centre, _ = hold_currents(scenario.workspace_center_m[None], scenario,
                                  starts=[pol * 0.25 * lim, pol * 0.5 * lim],
                                  use_polarity=False, near_a=pol * 0.25 * lim, descend=False)
        cur, self.residual = hold_currents(grid, scenario, starts=[centre[0]], use_polarity=False, descend=False)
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


class MinPowerStartPool:
    """Minimum-power holds (`hold_currents`, the solution the bench starts from) on a grid over the
    start box (episode.start_margin of the workspace, its centre included).

    Why a pool and not a table: the least-power coil set switches across the 3D workspace (the
    central coil alone on the axis), so it cannot be interpolated, and a fresh solve per reset
    costs ~0.15 s. Resets that should look like the bench's start draw a grid point instead.
    Points whose solve left a residual above 1e-6 of the weight are dropped.
    """

    def __init__(self, scenario: Scenario, points_per_axis: int = 7) -> None:
        half = scenario.workspace_half_m * scenario.episode.start_margin
        centre = scenario.workspace_center_m
        axes = [np.linspace(c - h, c + h, points_per_axis) for c, h in zip(centre, half, strict=True)]
        grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, scenario.dim)
        cur, residual = hold_currents(grid, scenario)
        good = residual < 1e-6
        self.pos_m = grid[good]
        self.current_a = cur[good]


def min_power_start_pool(scenario: Scenario) -> MinPowerStartPool:
    """The scenario's MinPowerStartPool, built once per Scenario object and cached on it."""
    pool = scenario.__dict__.get("_min_power_pool")
    if pool is None:
        pool = MinPowerStartPool(scenario)
        object.__setattr__(scenario, "_min_power_pool", pool)
    return pool
