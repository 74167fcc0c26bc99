"""Vectorized ball dynamics (SPEC §2): coil R-L currents driven by duty, dipole force, gravity,
buoyancy, added mass, linear + quadratic drag, box walls and coil keep-out, integrated with a
fixed sub-step by semi-implicit Euler. One code path for 1 and for N environments.

State is kept component-major ((D, N), (C, N)) for speed; `pos_m`, `vel_m_s`, `current_a`
are (N, D) / (N, C) views of it, writable in place.
"""

from __future__ import annotations

import math

from typing import Any

import numpy as np
from numpy.typing import DTypeLike

from pentabot.errors import UsageError
from pentabot.model.field import ForceKernel, gravity_potential, potential_energy
from pentabot.model.scenario import Scenario


class BallPhysics:
    """N independent rigs of one scenario, stepped together.

    `step(duty, duration_s)`: duty (N, C) in [-1, 1] (clipped; the driver also caps |duty| at
    scenario.max_duty), held for `duration_s`. Each sub-step updates the currents exactly,
    I <- I_ss + (I - I_ss) exp(-dt R / L) with I_ss = duty V / R, then the velocity with the
    force at the new current, then the position with the new velocity. `duty=None` holds the
    currents fixed (no R-L), which the integrator test uses.
    Walls: a ball crossing a workspace face is put back on it and its normal velocity zeroed
    (inelastic); `contact` (N,) says which envs touched a wall or a keep-out in the last step.
    """

    def __init__(
        self,
        scenario: Scenario,
        n_envs: int = 1,
        seed: int | np.random.SeedSequence | None = None,
        dtype: DTypeLike = np.float64,
    ):
        if n_envs < 1:
            raise UsageError(f"n_envs must be >= 1, got {n_envs}")
        self.scenario = s = scenario
        self.n_envs = n = int(n_envs)
        self.dim, self.n_coils = s.dim, s.n_coils
        self.dtype: np.dtype[Any] = np.dtype(dtype)
        self.rng = np.random.default_rng(seed)
        z = lambda *shape: np.zeros(shape, dtype=self.dtype)  # noqa: E731
        self._pos, self._vel, self._cur = z(s.dim, n), z(s.dim, n), z(s.n_coils, n)
        self._force, self._tmp, self._i_ss, self._speed, self._coef = (
            z(s.dim, n),
            z(s.dim, n),
            z(s.n_coils, n),
            z(n),
            z(n),
        )
        self._mask = np.zeros((s.dim, n), dtype=bool)
        self.contact = np.zeros(n, dtype=bool)
        self.t_s = np.zeros(n)
        self._pos[:] = s.workspace_center_m[:, None]
        self._kernel = ForceKernel(s.coil_centers_m, s.coil_axes, s.k, n, self.dtype, coef=s.field_coef)
        self._lo = s.workspace_lo_m.astype(self.dtype)[:, None]
        self._hi = s.workspace_hi_m.astype(self.dtype)[:, None]
        self._centers = s.coil_centers_m.astype(self.dtype)
        self._keepout2 = (s.keepout_radius_m + s.ball_radius_m) ** 2
        # Per-mass coefficients; plain floats here, (N,) arrays after randomize().
        self.inv_mass = 1.0 / s.effective_mass_kg
        self.weight_acc = s.net_weight_n / s.effective_mass_kg
        self.lin_drag_acc = s.linear_drag_n_s_m / s.effective_mass_kg
        self.quad_drag_acc = s.quadratic_drag_n_s2_m2 / s.effective_mass_kg
        # Per-coil driver coefficients, (C, 1) here ([[coils]] coil_r_ohm / coil_l_h), (C, N) after randomize().
        self.amp_per_duty = s.amp_per_duty_each[:, None]
        self.tau_s = s.coil_tau_each_s[:, None]
        self._max_duty = s.max_duty_each[:, None].astype(self.dtype)
        self._step_cache: list[Any] | None = None   # see _step_constants

    # ---- state views (N, D) / (N, C) ----
    @property
    def pos_m(self) -> np.ndarray:
        """Ball positions, m, (N, D) view."""
        return self._pos.T

    @pos_m.setter
    def pos_m(self, value: np.ndarray) -> None:
        self._pos.T[...] = value

    @property
    def vel_m_s(self) -> np.ndarray:
        """Ball velocities, m/s, (N, D) view."""
        return self._vel.T

    @vel_m_s.setter
    def vel_m_s(self, value: np.ndarray) -> None:
        self._vel.T[...] = value

    @property
    def current_a(self) -> np.ndarray:
        """Coil currents, A, (N, C) view."""
        return self._cur.T

    @current_a.setter
    def current_a(self, value: np.ndarray) -> None:
        self._cur.T[...] = value

    def reset(
        self,
        idx: np.ndarray | slice | None = None,
        pos_m: np.ndarray | None = None,
        vel_m_s: np.ndarray | None = None,
        current_a: np.ndarray | None = None,
    ) -> None:
        """Set the state of envs `idx` (all by default); unspecified parts become centre/0."""
        sel = slice(None) if idx is None else idx
        s = self.scenario
        self._pos[:, sel] = (s.workspace_center_m[:, None] if pos_m is None else np.asarray(pos_m).T)
        self._vel[:, sel] = 0.0 if vel_m_s is None else np.asarray(vel_m_s).T
        self._cur[:, sel] = 0.0 if current_a is None else np.asarray(current_a).T
        self.contact[sel] = False
        self.t_s[sel] = 0.0

    def randomize(self, rel_std: dict[str, float], idx: np.ndarray | None = None) -> None:
        """Domain randomization: scale per-env mass, field constant k, coil R, L or drag by
        (1 + rel_std * normal) (clipped to +-3 std). Keys: mass, k, coil_r, coil_l, drag."""
        n = self.n_envs
        known = {"mass", "k", "coil_r", "coil_l", "drag"}
        bad = set(rel_std) - known
        if bad:
            raise UsageError(f"randomize: unknown parameter(s) {sorted(bad)}; use {sorted(known)}")

        def draw(key: str) -> np.ndarray:
            z = np.clip(self.rng.standard_normal(n), -3, 3)
            return np.maximum(1.0 + rel_std.get(key, 0.0) * z, 0.05)

        self.set_variation(idx, mass_scale=draw("mass"), drag_scale=draw("drag"), r_scale=draw("coil_r"),
                           l_scale=draw("coil_l"), k_scale=draw("k"))

    def set_variation(self, idx: np.ndarray | None, mass_scale: np.ndarray, drag_scale: np.ndarray, r_scale: np.ndarray,
                      l_scale: np.ndarray, k_scale: np.ndarray, payload_kg: np.ndarray | float = 0.0,
                      coil_gain: np.ndarray | None = None, centers_m: np.ndarray | None = None,
                      axes: np.ndarray | None = None) -> None:
        """Set the plant of envs `idx` (all if None) off its nominal values: factors (N,) on the
        mass, drag, coil R and L and the field constant k; an extra point mass `payload_kg` (N,)
        (weight and inertia, no volume); per-coil field gains (N, C); per-env coil centres and axes
        (N, C, D). Every argument is indexed over all N envs; only rows `idx` are applied."""
        s, n = self.scenario, self.n_envs
        mass_scale = np.asarray(mass_scale, dtype=float)
        payload = np.broadcast_to(np.asarray(payload_kg, dtype=float), (n,))
        m_eff = s.effective_mass_kg * mass_scale + payload
        net_w = s.net_weight_n + ((mass_scale - 1.0) * s.total_mass_kg + payload) * 9.81
        fresh = {
            "inv_mass": 1.0 / m_eff,
            "weight_acc": net_w / m_eff,
            "lin_drag_acc": s.linear_drag_n_s_m * drag_scale / m_eff,
            "quad_drag_acc": s.quadratic_drag_n_s2_m2 * drag_scale / m_eff,
        }
        r_scale, l_scale = np.asarray(r_scale, dtype=float), np.asarray(l_scale, dtype=float)
        per_coil = {  # (C, N): the scenario's per-coil values times the per-env draw
            "amp_per_duty": s.amp_per_duty_each[:, None] / r_scale[None, :],
            "tau_s": s.coil_tau_each_s[:, None] * l_scale[None, :] / r_scale[None, :],
        }
        k_new = s.k * np.asarray(k_scale, dtype=float)
        sel = slice(None) if idx is None else idx
        for name, value in fresh.items():
            cur = np.broadcast_to(np.asarray(getattr(self, name), dtype=float), (n,)).copy()
            cur[sel] = value[sel]
            setattr(self, name, cur.astype(self.dtype))
        for name, value in per_coil.items():
            cur = np.broadcast_to(np.asarray(getattr(self, name), dtype=float), (self.n_coils, n)).copy()
            cur[:, sel] = value[:, sel]
            setattr(self, name, cur.astype(self.dtype))
        kern = self._kernel
        k_all = np.broadcast_to(np.asarray(kern.k, dtype=float), (n,)).copy()
        k_all[sel] = k_new[sel]
        kern.k = k_all.astype(self.dtype)
        if coil_gain is not None:  # on top of the scenario's own per-coil gains ([[coils]] k_scale)
            base = s.field_coef[:, 0].astype(float)[:, None]
            gain = np.broadcast_to(base if kern.gain_t is None else kern.gain_t, (self.n_coils, n)).astype(self.dtype)
            gain[:, sel] = (base * np.asarray(coil_gain, dtype=float).T)[:, sel]
            kern.gain_t = gain
        if centers_m is not None or axes is not None:
            c_all = np.broadcast_to(np.transpose(kern.c_t, (2, 1, 0)), (n, self.n_coils, self.dim)).copy()
            a_all = np.broadcast_to(np.transpose(kern.n_t, (2, 1, 0)), (n, self.n_coils, self.dim)).copy()
            if centers_m is not None:
                c_all[sel] = np.asarray(centers_m)[sel]
            if axes is not None:
                a_all[sel] = np.asarray(axes)[sel]
            kern.set_geometry(c_all, a_all)

    def amp_per_duty_env(self, idx: np.ndarray | slice | None = None) -> np.ndarray:
        """Steady-state current per unit duty (n, C) of envs `idx` (all by default), A."""
        sel = slice(None) if idx is None else idx
        return np.broadcast_to(np.asarray(self.amp_per_duty, dtype=float), (self.n_coils, self.n_envs))[:, sel].T

    def _per_env(self, value: float | np.ndarray) -> np.ndarray:
        return np.broadcast_to(np.asarray(value, dtype=float), (self.n_envs,))

    def hold_scale(self, idx: np.ndarray | slice | None = None) -> np.ndarray:
        """Factor on the nominal hold current for each env after randomize(): the force is
        linear in k and homogeneous in the currents, so I_hold scales with weight / k."""
        sel = slice(None) if idx is None else idx
        weight = self._per_env(self.weight_acc) / self._per_env(self.inv_mass)
        k_rel = self._per_env(self._kernel.k) / self.scenario.k
        if self._kernel.gain_t is not None:  # per-env coil gains relative to the scenario's own
            base = self.scenario.field_coef[:, 0].astype(float)[:, None]
            rel = np.broadcast_to(self._kernel.gain_t / base, (self.n_coils, self.n_envs))
            k_rel = k_rel * rel.mean(axis=0)
        return (weight / self.scenario.net_weight_n / k_rel)[sel]

    def step(self, duty: np.ndarray | None, duration_s: float | None = None) -> np.ndarray:
        """Advance all envs by `duration_s` (default: the control period); returns `contact` (N,)."""
        s = self.scenario
        duration = s.control_period_s if duration_s is None else float(duration_s)
        n_sub = max(1, int(round(duration / s.substep_s)))
        dt = duration / n_sub
        amp, decay, inv_m_dt, g_dt, lin_dt, quad_dt, has_drag, dt_c = self._step_constants(dt)
        if duty is not None:
            d = np.asarray(duty)
            if d.shape != (self.n_envs, self.n_coils):
                raise UsageError(f"duty must have shape ({self.n_envs}, {self.n_coils}), got {d.shape}")
            np.minimum(d.T, self._max_duty, out=self._i_ss)
            np.maximum(self._i_ss, -self._max_duty, out=self._i_ss)
            self._i_ss *= amp
        else:
            decay = None  # currents held fixed
        pos, vel, cur, f, tmp = self._pos, self._vel, self._cur, self._force, self._tmp
        speed, coef = self._speed, self._coef
        self.contact[:] = False
        for _ in range(n_sub):
            if decay is not None:
                cur -= self._i_ss
                cur *= decay
                cur += self._i_ss
            self._kernel.force(pos, cur, f)
            f *= inv_m_dt
            f[-1] -= g_dt
            if has_drag:
                np.multiply(vel, vel, out=tmp)
                np.add.reduce(tmp, axis=0, out=speed)
                np.sqrt(speed, out=speed)
                np.multiply(speed, quad_dt, out=coef)
                coef += lin_dt
                np.multiply(vel, coef, out=tmp)
                f -= tmp
            vel += f
            np.multiply(vel, dt_c, out=tmp)
            pos += tmp
            if s.walls:
                self._walls()
            else:
                self._keepout()
        self.t_s += duration
        return self.contact

    def _step_constants(self, dt: float) -> tuple[Any, ...]:
        """The per-sub-step coefficients for sub-step `dt`: amps per duty, the currents' decay
        towards their steady state, the per-mass terms times dt, whether there is drag, dt.
        Cached while the plant's coefficient objects stay the same (set_variation replaces
        them; the cache holds them, so a new object cannot take an old one's identity), the dt
        terms while dt does: a one-ball step at 1 kHz spends more in small numpy calls than in
        its arithmetic."""
        coeffs = (self.amp_per_duty, self.tau_s, self.inv_mass, self.weight_acc, self.lin_drag_acc,
                  self.quad_drag_acc)
        cached = self._step_cache
        if cached is None or not all(a is b for a, b in zip(cached[0], coeffs, strict=True)):
            base = (np.asarray(self.amp_per_duty, dtype=self.dtype), np.asarray(self.tau_s, dtype=float))
            cached = self._step_cache = [coeffs, base, None, None]
        elif cached[2] == dt:
            return cached[3]
        amp, tau = cached[1]

        def times_dt(value: Any) -> Any:
            # a scalar of the state's dtype, as the 0-d array this replaced: the same products
            return self.dtype.type(value * dt) if isinstance(value, float) else np.asarray(value * dt, dtype=self.dtype)

        lin_dt, quad_dt = times_dt(self.lin_drag_acc), times_dt(self.quad_drag_acc)
        consts = (amp, np.exp(-dt / tau).astype(self.dtype), times_dt(self.inv_mass), times_dt(self.weight_acc),
                  lin_dt, quad_dt, bool(np.any(lin_dt != 0) or np.any(quad_dt != 0)), self.dtype.type(dt))
        cached[2:] = [dt, consts]
        return consts

    def _walls(self) -> None:
        pos, vel, mask = self._pos, self._vel, self._mask
        for bound, cmp, clamp in ((self._lo, np.less, np.maximum), (self._hi, np.greater, np.minimum)):
            cmp(pos, bound, out=mask)
            if mask.any():
                clamp(pos, bound, out=pos)
                np.copyto(vel, 0.0, where=mask)
                self.contact |= mask.any(axis=0)

    def _keepout(self) -> None:
        # Only reachable without walls (check_geometry keeps the box clear of keep-outs).
        r2 = self._kernel.r2  # distances at the start of this sub-step: cheap and one step late at most
        inside = r2 < self._keepout2
        if not inside.any():
            return
        radius = math.sqrt(self._keepout2)
        for ci, env in zip(*np.nonzero(inside), strict=True):
            d = self._pos[:, env] - self._centers[ci]
            dist = float(np.linalg.norm(d)) or 1e-12
            normal = d / dist
            self._pos[:, env] = self._centers[ci] + normal * radius
            vn = float(self._vel[:, env] @ normal)
            if vn < 0:
                self._vel[:, env] -= vn * normal
            self.contact[env] = True

    def energy_j(self) -> np.ndarray:
        """Total energy per env, J: magnetic U + kinetic (with added mass) + gravity-buoyancy."""
        s = self.scenario
        pos, vel, cur = self.pos_m.astype(float), self.vel_m_s.astype(float), self.current_a.astype(float)
        kinetic = 0.5 * s.effective_mass_kg * np.sum(vel**2, axis=1)
        return potential_energy(pos, cur, s) + kinetic + gravity_potential(pos, s)
