"""The field of a finite coil (a thick solenoid, uniformly wound) and its multipole expansion.

The point dipole (pentabot.model.field) is the far field of a coil. A real coil of outer
radius R and length L is a distributed current; outside the sphere that holds all of its
windings its field is exactly a sum of axial (zonal) multipoles of odd order l = 1, 3, 5, ...
(even orders vanish by the coil's mirror symmetry):

    b(r) = sum_l c_l r^-(l+2) [((l+1) P_l(s) + s P_l'(s)) u - P_l'(s) n],   s = n.u

with c_1 = 1 (the unit far-field moment that the scenario's k refers to) and c_l in m^(l-1).
`multipole_coefficients` computes c_l of a thick solenoid exactly (a loop of radius a at axial
offset z0 contributes 2 C^(3/2)_(l-1)(z0/R0) R0^(l-1) / (l+1), R0 = sqrt(a^2 + z0^2), averaged
over the winding cross-section with weight a^2); the simulator evaluates the truncated series
analytically (field.ForceKernel), as fast as a lookup and exact to the truncation.
`solenoid_field` is the reference: Biot-Savart over current loops (complete elliptic integrals
by the arithmetic-geometric mean), Gauss-Legendre over the winding; it checks the series and
measures the dipole's error (`pentabot bench field`).
Units: m; fields per ampere-turn normalized to the unit far-field moment (as the dipole kernel).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Orders of the series the simulator evaluates (field.ForceKernel has these written out).
MULTIPOLE_ORDERS = (1, 3, 5)


@dataclass(frozen=True)
class CoilShape:
    """A thick solenoid: winding between two radii over an axial length, centred on the coil centre."""

    inner_radius_m: float = 0.005
    outer_radius_m: float = 0.015
    length_m: float = 0.04

    @property
    def source_radius_m(self) -> float:
        """Radius of the smallest sphere about the centre that holds every winding: the series
        converges outside it."""
        return float(np.hypot(self.outer_radius_m, 0.5 * self.length_m))


def _winding_nodes(shape: CoilShape, n_r: int, n_z: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Loop radii, axial offsets and weights (sum 1) of a Gauss-Legendre rule over the winding."""
    xr, wr = np.polynomial.legendre.leggauss(n_r)
    xz, wz = np.polynomial.legendre.leggauss(n_z)
    lo, hi = shape.inner_radius_m, shape.outer_radius_m
    a = 0.5 * (hi + lo) + 0.5 * (hi - lo) * xr
    z0 = 0.5 * shape.length_m * xz
    aa, zz = np.meshgrid(a, z0, indexing="ij")
    w = np.outer(wr, wz)
    return aa.ravel(), zz.ravel(), (w / w.sum()).ravel()


def _gegenbauer_3_2(n: int, x: np.ndarray) -> np.ndarray:
    """Gegenbauer polynomial C_n^(3/2)(x) by its three-term recurrence."""
    c_prev, c = np.ones_like(x), 3.0 * x
    if n == 0:
        return c_prev
    for k in range(2, n + 1):
        c_prev, c = c, (2.0 * x * (k + 0.5) * c - (k + 1.0) * c_prev) / k
    return c


def multipole_coefficients(shape: CoilShape, orders: tuple[int, ...] = MULTIPOLE_ORDERS,
                           n_r: int = 24, n_z: int = 32) -> np.ndarray:
    """c_l (m^(l-1)) of the coil's field for each order in `orders`, with c_1 = 1."""
    a, z0, w = _winding_nodes(shape, n_r, n_z)
    moment = w * a**2  # each loop's share of the moment
    r0 = np.hypot(a, z0)
    x = z0 / r0
    out = []
    for order in orders:
        per_loop = 2.0 * _gegenbauer_3_2(order - 1, x) * r0 ** (order - 1) / (order + 1)
        out.append(float(np.sum(moment * per_loop) / np.sum(moment)))
    return np.asarray(out)


def _ellipke(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Complete elliptic integrals K(m), E(m) (parameter m = k^2 < 1) by the arithmetic-geometric mean."""
    a = np.ones_like(m)
    b = np.sqrt(1.0 - m)
    c_sum = 0.5 * m  # sum 2^(n-1) c_n^2 with c_0^2 = m
    power = 0.5
    for _ in range(30):
        c = 0.5 * (a - b)
        a, b = 0.5 * (a + b), np.sqrt(a * b)
        power *= 2.0
        c_sum = c_sum + power * c * c
        if np.all(np.abs(c) < 1e-15):
            break
    k = np.pi / (2.0 * a)
    return k, k * (1.0 - c_sum)


def loop_field(rho_m: np.ndarray, z_m: np.ndarray, radius_m: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(B_rho, B_z) of a unit-current loop (radius `radius_m`, in the plane z = 0) in units of mu0/4pi."""
    rho = np.maximum(np.asarray(rho_m, float), 1e-12)
    z = np.asarray(z_m, float)
    a = radius_m
    big = (a + rho) ** 2 + z**2
    small = (a - rho) ** 2 + z**2
    k_m, e_m = _ellipke(4.0 * a * rho / big)
    root = np.sqrt(big)
    b_z = 2.0 / root * (k_m + (a**2 - rho**2 - z**2) / small * e_m)
    b_rho = 2.0 * z / (rho * root) * (-k_m + (a**2 + rho**2 + z**2) / small * e_m)
    return b_rho, b_z


def solenoid_field(pos_m: np.ndarray, center_m: np.ndarray, axis: np.ndarray, shape: CoilShape,
                   n_r: int = 12, n_z: int = 16) -> np.ndarray:
    """The finite coil's field per unit far-field moment at `pos_m` (N, D), shape (N, D): the
    reference the multipole series and the dipole kernel are measured against. Works in 2D
    (the coil axis in the plane) and 3D."""
    pos = np.atleast_2d(np.asarray(pos_m, float))
    n = np.asarray(axis, float) / np.linalg.norm(axis)
    d = pos - np.asarray(center_m, float)
    z = d @ n
    radial = d - z[:, None] * n
    rho = np.linalg.norm(radial, axis=1)
    rho_hat = radial / np.maximum(rho, 1e-12)[:, None]
    a, z0, w = _winding_nodes(shape, n_r, n_z)
    b_rho = np.zeros(len(pos))
    b_z = np.zeros(len(pos))
    for ak, zk, wk in zip(a, z0, w, strict=True):
        br, bz = loop_field(rho, z - zk, ak)
        b_rho += wk * br
        b_z += wk * bz
    moment = float(np.sum(w * np.pi * a**2))
    return (b_rho[:, None] * rho_hat + b_z[:, None] * n) / moment
