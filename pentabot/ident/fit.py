"""Identification by multiple shooting: the log is cut into short windows; in each window the
model of the ball (rig.py's module docstring) is simulated from a free initial position and
velocity with the logged duties, and all windows share the rig's constants. A Levenberg-
Marquardt fit minimizes the measured-minus-simulated positions over everything; the windows'
initial states are eliminated per window (Schur complement), so the fit costs little more
than the simulation. The camera latency is the whole number of frames that fits best.

Why windows: the held ball is open-loop unstable, so one simulation over the whole log diverges.
Why 0.2 s (WINDOW_STEPS = 20): the 3D rig's vertical mode grows ~e^8 over the former 0.4 s, and
there the fit stalled on noisy rigs: on a 3D rig with 0.9 mm of noise it stopped with the gains
and the weight 10-20 % high, while a fit started at the truth (with its window states) ended at
a lower cost (chi^2 ~300 lower) within 0.5 % of it, and the cost fell monotonically along the
line between them, so a stall of the joint steps of states and constants in a curved valley,
not a local minimum nor a bias of the estimator. With 0.2 s windows (and the decimated feedback
below) the fits from the nominal and from the truth end at the same point. Why simulate positions instead of
differentiating them: 1 mm of noise differentiated twice at 100 Hz is ~g of acceleration noise.

Parameters, in the fit's own units: log gain_i, log tau_i per coil, gnet / 10 m/s^2, log of the
drag factor on the nominal drag-per-mass. The currents are those the duties drive through the
R-L lag: the board reports the applied duties, no current (protocol/spec.yaml, telemetry), so
L/R is seen only as the lag (1.7 ms against the 10 ms period) of each duty step in the
position response; a PRBS that switches every 1-3 periods carries the most of it (a chirp to
20 Hz far less).

What limits the estimates (measured on synthetic rigs, `pentabot bench ident`):
- L/R and the latency are confounded: a lag of several ms fits nearly as well as one more
  frame of latency, and with L/R free the fit picked the wrong latency on noisy rigs and then
  missed the gains by 3-5 %. A log-normal prior on L/R (TAU_PRIOR_LOG_STD around the nominal
  value: the bench's R +-20 % and L +-30 %) keeps it physical; where the log tells L/R well
  (low noise) the data outweigh the prior.
- The closed loop feeds the camera noise into the duties, and a window whose own measurements
  both fix its state and explain the response to those duties is biased (and, at 0.4 s, made
  the fit stall); the excitation run therefore decimates its feedback (pentabot.ident.excite,
  fresh_every 2) and the fit leaves the rows the feedback used out of the residuals
  (decimated_fresh). Measured on one 3D rig with 0.9 mm of noise, 20-step windows: gains
  -2.5..+0.6 % and weight +1 % with the decimated feedback, against +5..+11 % and +13 % without.
- The curvature's standard deviations assume independent residuals; the fit states the larger
  of those and the sandwich estimate from the windows' own scores.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pentabot.errors import UsageError
from pentabot.ident.log_data import IdentData
from pentabot.ident.rig import Dynamics, RigParams, dynamics_of
from pentabot.model.field import ForceKernel
from pentabot.model.scenario import Scenario

POS_SCALE_M = 1e-3      # fit units of the window states
VEL_SCALE_M_S = 1e-2
GNET_SCALE = 10.0
WALL_MARGIN_M = 1.5e-3  # a window with the ball this close to a wall is not used (contact is not modelled)
WARMUP_S = 0.5
WINDOW_STEPS = 20      # fit window, control periods (see the module docstring)
MIN_HOLD_S = 6.0        # less hold in usable windows than this: the log is too short
MAX_REL_STD = 0.10      # a field gain or the net weight less certain than this: refuse
TAU_FLOOR = 0.2         # a fitted coil lag below this fraction of nominal: not identified
MAX_PARAM_STEP = 0.15   # largest change of a fit parameter per iteration (log units: 15 %)
TAU_PRIOR_LOG_STD = 0.35  # the L/R prior's width (log units): the bench's R +-20 % and L +-30 % at 1.5 sigma


class IdentificationError(UsageError):
    """A log identification cannot use (too short, unexcited): one clear reason."""


@dataclass
class Windows:
    """The fit's data: W windows of S steps starting at measurement rows `start`."""

    start: np.ndarray        # (W,) row of each window's first measurement
    steps: int               # S


@dataclass
class FitResult:
    """One identification: estimates, their standard deviations, the fit's residuals."""

    dynamics: Dynamics
    rel_std: dict[str, np.ndarray]           # gain, tau (per coil), gnet, drag: relative std
    latency_cost: dict[int, float]           # candidate latency -> cost (sum of squared residuals / sigma^2)
    latency_margin: float                    # cost of the second best latency minus the best, in noise units
    noise_m: float
    n_windows: int
    duration_s: float
    excited: bool                            # the log carries an excitation
    tau_identified: bool = True              # False: the coil lag was not identifiable, nominal kept
    t_s: np.ndarray = field(repr=False, default=None)  # type: ignore[assignment]  # set by the fit       # (W, S+1) times of the residuals
    resid_m: np.ndarray = field(repr=False, default=None)  # type: ignore[assignment]  # set by the fit   # (W, S+1, D)
    meas_m: np.ndarray = field(repr=False, default=None)  # type: ignore[assignment]  # set by the fit
    sim_m: np.ndarray = field(repr=False, default=None)  # type: ignore[assignment]  # set by the fit


    def latency_frames_text(self) -> str:
        """How sure the latency is: the runner-up's extra cost in noise units (chi^2)."""
        return f"{'clear' if self.latency_margin >= 25 else 'weak'}, dchi2 {self.latency_margin:.0f}"


class ShootingModel:
    """Simulates many windows (and perturbed copies) at once, as pentabot.sim.physics steps."""

    def __init__(self, scn: Scenario, data: IdentData, windows: Windows, latency: int) -> None:
        self.scn = scn
        self.dim, self.n_coils = scn.dim, scn.n_coils
        self.period = scn.control_period_s
        self.n_sub = scn.substeps
        self.dt = self.period / self.n_sub
        self.steps = windows.steps
        self.horizon = windows.steps   # steps simulated and compared (shorter while starting up)
        self.latency = latency
        start = windows.start
        self.w = len(start)
        rows = start[:, None] + np.arange(self.steps + 1)[None, :]
        self.meas = data.pos_m[rows]                                  # (W, S+1, D)
        # rows whose measurement fed the duties (an excitation run's fresh rows when its feedback
        # was decimated) are left out of the residuals: see pentabot.ident.excite
        self.weight = (~decimated_fresh(data)[rows]).astype(float)[:, :, None]   # (W, S+1, 1)
        self.t = data.t_s[rows]
        self.duty_rows = (start - latency)[:, None] + np.arange(self.steps)[None, :]   # (W, S)
        self.duty_all = np.clip(data.duty, -scn.max_duty_each, scn.max_duty_each)
        self.duty = self.duty_all[self.duty_rows]                     # (W, S, C)
        m_eff = scn.effective_mass_kg
        self.lin0 = scn.linear_drag_n_s_m / m_eff
        self.quad0 = scn.quadratic_drag_n_s2_m2 / m_eff
        self._kernels: dict[int, ForceKernel] = {}
        # a log-normal prior on the coil lag L/R (the rig's inductance and resistance are within
        # tens of % of the nominal ones): where the log barely tells L/R, it keeps L/R from
        # running away to absorb a wrong latency; prior_s2 is the noise variance (fit units)
        # that weighs it against the residuals, re-estimated as the fit proceeds
        c = self.n_coils
        self.prior_mean = np.full(2 * c + 2, np.nan)
        self.prior_mean[c:2 * c] = np.log(scn.coil_tau_each_s)
        self.prior_std = np.full(2 * c + 2, np.inf)
        self.prior_std[c:2 * c] = TAU_PRIOR_LOG_STD
        self.prior_s2 = 0.1

    def prior_weight(self) -> np.ndarray:
        """(P,) weight of each parameter's prior against the residuals (0: no prior)."""
        return np.where(np.isfinite(self.prior_std), self.prior_s2 / self.prior_std**2, 0.0)

    def prior_terms(self, theta: np.ndarray) -> tuple[float, np.ndarray]:
        """The prior's cost and half-gradient at `theta` (the Gauss-Newton blocks' units)."""
        w = self.prior_weight()
        dev = np.where(w > 0, theta - np.nan_to_num(self.prior_mean), 0.0)
        return float(np.sum(w * dev * dev)), w * dev

    def noise_s2(self, r0: np.ndarray, n_par: int) -> float:
        """The residuals' variance per measurement (fit units)."""
        h = self.horizon + 1
        n_obs = int(np.count_nonzero(np.broadcast_to(self.weight[:, :h], self.meas[:, :h].shape)))
        return float(np.sum(r0 * r0)) / max(n_obs - n_par, 1)

    def kernel(self, n: int) -> ForceKernel:
        if n not in self._kernels:
            # the nominal scenario's field model (dipole or finite coil): gains are relative to it
            self._kernels[n] = ForceKernel(self.scn.coil_centers_m, self.scn.coil_axes, 1.0, n,
                                           coef=self.scn.field_coef)
        return self._kernels[n]

    def start_currents(self, tau_s: np.ndarray) -> np.ndarray:
        """u (W, C) at each window's start: the duty history through the exact R-L lag per period."""
        from scipy.signal import lfilter

        a = np.exp(-self.period / np.asarray(tau_s, float))
        d = self.duty_all
        u = np.empty_like(d)
        for i in range(self.n_coils):
            zi = np.array([a[i] * d[0, i]])  # start in steady state at the first duty
            u[:, i] = lfilter([1.0 - a[i]], [1.0, -a[i]], d[:, i], zi=zi)[0]
        # u[k] is after period k; the window's first period starts with u after period k-1
        prev = np.vstack([d[:1], u[:-1]])
        return prev[self.duty_rows[:, 0]]

    def simulate(self, z_state: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Positions (V, W, S+1, D) for window states (V, W, 2D) and parameters (V, P)."""
        v_n, w = z_state.shape[0], self.w
        D, C = self.dim, self.n_coils
        n = v_n * w
        gain = np.exp(theta[:, :C])                   # (V, C)
        tau = np.exp(theta[:, C:2 * C])
        gnet = theta[:, 2 * C] * GNET_SCALE
        drag = np.exp(theta[:, 2 * C + 1])
        pos = np.ascontiguousarray((z_state[..., :D] * POS_SCALE_M).reshape(n, D).T)
        vel = np.ascontiguousarray((z_state[..., D:] * VEL_SCALE_M_S).reshape(n, D).T)
        u = np.concatenate([self.start_currents(tau[j])[None] for j in range(v_n)]).reshape(n, C).T.copy()
        gain_n = np.repeat(gain, w, axis=0).T          # (C, N)
        decay = np.repeat(np.exp(-self.dt / tau), w, axis=0).T
        g_dt = np.repeat(gnet, w) * self.dt
        lin_dt = np.repeat(drag, w) * self.lin0 * self.dt
        quad_dt = np.repeat(drag, w) * self.quad0 * self.dt
        duty = np.tile(self.duty, (v_n, 1, 1)).transpose(1, 2, 0)   # (S, C, N)
        kern = self.kernel(n)
        f = np.empty((D, n))
        cur = np.empty((C, n))
        h = self.horizon
        out = np.empty((h + 1, D, n))
        out[0] = pos
        # a wild trial step must not send a simulated ball into a coil (singular field)
        lo = (self.scn.workspace_lo_m - 0.01)[:, None]
        hi = (self.scn.workspace_hi_m + 0.01)[:, None]
        for s in range(h):
            d = duty[s]
            for _ in range(self.n_sub):
                u -= d
                u *= decay
                u += d
                np.multiply(u, gain_n, out=cur)
                kern.force(pos, cur, f)
                f *= self.dt
                f[-1] -= g_dt
                speed = np.sqrt(np.sum(vel * vel, axis=0))
                f -= (lin_dt + quad_dt * speed) * vel
                vel += f
                np.clip(vel, -2.0, 2.0, out=vel)
                pos = np.clip(pos + vel * self.dt, lo, hi)
            out[s + 1] = pos
        return out.reshape(h + 1, D, v_n, w).transpose(2, 3, 0, 1)

    def residuals(self, z_state: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """(V, W, (S+1) D) simulated minus measured, in units of POS_SCALE_M."""
        sim = self.simulate(z_state, theta)
        h = self.horizon + 1
        r = (sim - self.meas[None, :, :h]) * (self.weight[None, :, :h] / POS_SCALE_M)
        return r.reshape(sim.shape[0], self.w, -1)


def decimated_fresh(data: IdentData) -> np.ndarray:
    """(K,) the rows to leave out of the residuals: fresh rows (those the excitation's feedback
    used) next to a row it did not use. Where the feedback took every row (no decimation, or a
    hold that fell back to it) all rows count."""
    if data.fresh is None:
        return np.zeros(len(data.t_s), bool)
    f = np.asarray(data.fresh, bool)
    stale = ~f
    near = np.zeros_like(f)
    near[1:] |= stale[:-1]
    near[:-1] |= stale[1:]
    return f & near


def _initial_states(model: ShootingModel) -> np.ndarray:
    """Window states from a quadratic fit of each window's measurements (W, 2D), fit units."""
    S = model.steps
    t = np.arange(S + 1) * model.period
    basis = np.stack([np.ones_like(t), t, 0.5 * t * t], axis=1)
    coef = np.linalg.lstsq(basis, model.meas.transpose(1, 0, 2).reshape(S + 1, -1), rcond=None)[0]
    coef = coef.reshape(3, model.w, model.dim)
    return np.concatenate([coef[0] / POS_SCALE_M, coef[1] / VEL_SCALE_M_S], axis=1)


def _jacobians(model: ShootingModel, z: np.ndarray, theta: np.ndarray, h_state: float,
               h_param: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Residuals r0 (W, R) and their forward-difference Jacobians in each window's states
    js (ns, W, R) and in the parameters jp (P, W, R), from one batched simulation."""
    ns, npar = z.shape[1], theta.size
    v_n = 1 + ns + npar
    zs = np.repeat(z[None], v_n, axis=0)
    th = np.repeat(theta[None], v_n, axis=0)
    for j in range(ns):
        zs[1 + j, :, j] += h_state
    for j in range(npar):
        th[1 + ns + j, j] += h_param
    r = model.residuals(zs, th)                          # (V, W, R)
    r0 = r[0]
    return r0, (r[1:1 + ns] - r0[None]) / h_state, (r[1 + ns:] - r0[None]) / h_param


def _normal_blocks(model: ShootingModel, z: np.ndarray, theta: np.ndarray, h_state: float = 1e-4,
                   h_param: float = 1e-5):
    """Residuals and the Gauss-Newton blocks (forward differences, one batched simulation)."""
    r0, js, jp = _jacobians(model, z, theta, h_state, h_param)
    a = np.einsum("iwr,jwr->wij", js, js)                # (W, ns, ns)
    b = np.einsum("iwr,pwr->wip", js, jp)                # (W, ns, P)
    c = np.einsum("pwr,qwr->pq", jp, jp)                 # (P, P)
    gs = np.einsum("iwr,wr->wi", js, r0)
    gp = np.einsum("pwr,wr->p", jp, r0)
    _, g_prior = model.prior_terms(theta)
    c = c + np.diag(model.prior_weight())
    gp = gp + g_prior
    return r0, a, b, c, gs, gp


def _window_scores(model: ShootingModel, z: np.ndarray, theta: np.ndarray, h_state: float = 1e-4,
                   h_param: float = 1e-5) -> np.ndarray:
    """(W, P) each window's gradient of the cost in the parameters with its own states
    eliminated (profiled), at (z, theta): their spread gives the sandwich covariance."""
    r0, js, jp = _jacobians(model, z, theta, h_state, h_param)
    a = np.einsum("iwr,jwr->wij", js, js) + 1e-9 * np.eye(z.shape[1])
    b = np.einsum("iwr,pwr->wip", js, jp)
    gs = np.einsum("iwr,wr->wi", js, r0)
    gp = np.einsum("pwr,wr->wp", jp, r0)
    return gp - np.einsum("wip,wi->wp", b, np.linalg.solve(a, gs[..., None])[..., 0])


def _solve_step(a, b, c, gs, gp, lam, fixed=None):
    """The LM step with the window states eliminated (Schur complement); `fixed` (P,) bool
    holds parameters where they are."""
    ns = a.shape[1]
    if fixed is not None and fixed.any():
        b = b.copy()
        b[:, :, fixed] = 0.0
        c = c.copy()
        c[fixed, :] = 0.0
        c[:, fixed] = 0.0
        c[fixed, fixed] = 1.0
        gp = np.where(fixed, 0.0, gp)
    a_d = a + lam * (np.einsum("wii->wi", a)[:, :, None] * np.eye(ns) + 1e-9 * np.eye(ns))
    a_inv = np.linalg.inv(a_d)
    c_d = c + lam * (np.diag(np.diag(c)) + 1e-9 * np.eye(c.shape[0]))
    schur = c_d - np.einsum("wip,wij,wjq->pq", b, a_inv, b)
    rhs = gp - np.einsum("wip,wij,wj->p", b, a_inv, gs)
    dp = -np.linalg.solve(schur, rhs)
    # a trust region on the shared constants (a wild step sends every window astray); the
    # window states then follow the shortened step
    big = np.max(np.abs(dp)) / MAX_PARAM_STEP
    if big > 1.0:
        dp = dp / big
    ds = -np.einsum("wij,wj->wi", a_inv, gs + np.einsum("wip,p->wi", b, dp))
    return ds, dp


def fit_staged(model: ShootingModel, z: np.ndarray, theta: np.ndarray, iters: int = 30, fixed=None):
    """Fit over growing horizons (6 steps, then double, up to the window): each stage starts the
    next one's window states where the unstable motion is still near-linear."""
    h = min(6, model.steps)
    while True:
        model.horizon = h
        last = h >= model.steps
        z, theta, cost, blocks = fit_latency(model, z, theta, iters=iters if last else 8, fixed=fixed)
        model.prior_s2 = model.noise_s2(blocks[0], z.size + theta.size)
        if last:
            return z, theta, cost, blocks
        h = min(2 * h, model.steps)


def _clip_params(theta: np.ndarray, n_coils: int) -> None:
    """Keep the parameters physical (in place): tau within 6 us..0.14 s, drag factor 0.05..20."""
    theta[n_coils:2 * n_coils] = np.clip(theta[n_coils:2 * n_coils], -12.0, -2.0)
    theta[2 * n_coils + 1] = np.clip(theta[2 * n_coils + 1], -3.0, 3.0)


def fit_latency(model: ShootingModel, z: np.ndarray, theta: np.ndarray, iters: int = 30, tol: float = 1e-7,
                fixed=None):
    """Levenberg-Marquardt from (z, theta); returns (z, theta, cost, blocks at the solution)."""
    r0, a, b, c, gs, gp = _normal_blocks(model, z, theta)
    cost = float(np.sum(r0 * r0)) + model.prior_terms(theta)[0]
    for _ in range(iters):
        improved, rel = False, 0.0
        lam = 1e-3  # restarted every iteration: a damping grown on one bad step stalls the next ones
        for _ in range(8):
            ds, dp = _solve_step(a, b, c, gs, gp, lam, fixed)
            z_new, th_new = z + ds, theta + dp
            _clip_params(th_new, model.n_coils)
            r_new = model.residuals(z_new[None], th_new[None])[0]
            new_cost = float(np.sum(r_new * r_new)) + model.prior_terms(th_new)[0]
            if np.isfinite(new_cost) and new_cost < cost:
                improved = True
                rel = (cost - new_cost) / max(cost, 1e-30)
                z, theta, cost = z_new, th_new, new_cost
                break
            lam *= 10
        if not improved:
            break
        r0, a, b, c, gs, gp = _normal_blocks(model, z, theta)
        if rel < tol:
            break
    r0, a, b, c, gs, gp = _normal_blocks(model, z, theta)
    return z, theta, float(np.sum(r0 * r0)) + model.prior_terms(theta)[0], (r0, a, b, c)


def choose_windows(scn: Scenario, data: IdentData, steps: int, max_latency: int) -> Windows:
    """Non-overlapping windows whose measurements are valid and clear of the walls."""
    lo = scn.workspace_lo_m + WALL_MARGIN_M
    hi = scn.workspace_hi_m - WALL_MARGIN_M
    ok = data.valid & np.all((data.pos_m > lo) & (data.pos_m < hi), axis=1) & np.all(np.isfinite(data.duty), axis=1)
    first = max(int(round(WARMUP_S / scn.control_period_s)), max_latency)
    starts = []
    k = first
    n = len(data.t_s)
    while k + steps < n:
        if ok[k:k + steps + 1].all():
            starts.append(k)
            k += steps
        else:
            k += 1
    return Windows(np.asarray(starts, int), steps)


def check_data(scn: Scenario, data: IdentData, windows: Windows) -> None:
    """Refuse a log identification cannot use, with the one reason."""
    period = scn.control_period_s
    if abs(data.period_s - period) > 0.05 * period:
        raise IdentificationError(
            f"{data.path}: the log's control period is {data.period_s * 1e3:.2f} ms, the scenario's "
            f"{period * 1e3:.2f} ms: identify with the scenario the run used (--scenario)")
    usable_s = len(windows.start) * windows.steps * period
    if usable_s < MIN_HOLD_S - 1e-9:
        raise IdentificationError(
            f"{data.path}: too short: {usable_s:.1f} s of the ball held clear of the walls "
            f"({len(data.t_s) * period:.1f} s logged), need at least {MIN_HOLD_S:.1f} s; "
            f"record a longer run, e.g. `pentabot run ... --excite --duration-s 60`")
    rows = (windows.start[:, None] + np.arange(windows.steps)[None, :]).ravel()
    spread = np.std(data.duty[rows], axis=0)
    flat = np.flatnonzero(spread < 2e-3)
    if flat.size:
        raise IdentificationError(
            f"{data.path}: unexcited: the duty of coil {int(flat[0])} barely changes (std {spread[flat[0]]:.1e}) "
            f"while the ball is held, so its field gain cannot be told from the weight; record a run with "
            f"`--excite` (or one that moves the ball between targets)")


def identify_dynamics(scn: Scenario, data: IdentData, steps: int = WINDOW_STEPS, max_latency: int = 4,
                      progress=None, latencies: list[int] | None = None, start: Dynamics | None = None) -> FitResult:
    """Fit the rig's Dynamics to a log made on the scenario `scn`'s geometry: the latency is
    chosen among 0..max_latency frames (or among `latencies`), the constants start from the
    nominal scenario's (or from `start`)."""
    if data.pos_m.shape[1] != scn.dim or data.duty.shape[1] != scn.n_coils:
        raise IdentificationError(f"{data.path}: the log does not match scenario {scn.name} "
                                  f"({data.pos_m.shape[1]}D, {data.duty.shape[1]} coils)")
    windows = choose_windows(scn, data, steps, max_latency)
    check_data(scn, data, windows)
    nominal = dynamics_of(scn, RigParams.nominal(scn))
    C = scn.n_coils
    first = start if start is not None else nominal
    drag0 = np.log(first.drag_lin_1_s / nominal.drag_lin_1_s) if nominal.drag_lin_1_s > 0 else 0.0
    theta0 = np.concatenate([np.log(first.gain), np.log(first.tau_s), [first.gnet_m_s2 / GNET_SCALE], [drag0]])
    theta_nominal_tau = np.log(nominal.tau_s)
    costs: dict[int, float] = {}
    subs: dict[int, np.ndarray] = {}
    # Pick the latency on a subset of windows (cheap), then fit all windows at that latency.
    sub = Windows(windows.start[:: max(1, len(windows.start) // 36)], steps)
    for lat in (latencies if latencies is not None else range(max_latency + 1)):
        model = ShootingModel(scn, data, sub, lat)
        z, th, cost, _ = fit_staged(model, _initial_states(model), theta0.copy(), iters=10)
        costs[lat] = cost
        subs[lat] = th
        if progress:
            progress(lat)
    # the two best latencies of the subset, each fitted on all windows: the better one wins
    ranked = sorted(costs, key=lambda lat: costs[lat])[:2]
    fits = {}
    for lat in ranked:
        model = ShootingModel(scn, data, windows, lat)
        fits[lat] = (model, *fit_staged(model, _initial_states(model), subs[lat].copy(), iters=30))
    lat = min(fits, key=lambda k: fits[k][3])
    if len(fits) > 1:
        costs.update({k: v[3] for k, v in fits.items()})
    model, z, theta, cost, (r0, a, b, c) = fits[lat]
    tau_fit = np.exp(theta[C:2 * C])
    tau_identified = bool(np.all(tau_fit > TAU_FLOOR * nominal.tau_s))
    if not tau_identified:
        # the coil lag ran to zero: under feedback the camera noise in the duties pulls it there
        # (see the module docstring); keep the nominal lag and fit the rest with it
        fixed = np.zeros(theta.size, bool)
        fixed[C:2 * C] = True
        theta[C:2 * C] = theta_nominal_tau
        z, theta, cost, (r0, a, b, c) = fit_staged(model, _initial_states(model), theta, iters=30, fixed=fixed)
    s2 = model.noise_s2(r0, z.size + theta.size)
    noise_m = float(np.sqrt(s2) * POS_SCALE_M)
    a_inv = np.linalg.inv(a + 1e-9 * np.eye(a.shape[1]))
    schur = c - np.einsum("wip,wij,wjq->pq", b, a_inv, b)
    free = np.ones(theta.size, bool)
    if not tau_identified:
        free[C:2 * C] = False
    std = np.zeros(theta.size)
    bread = np.linalg.pinv(schur[np.ix_(free, free)])
    # the larger of the curvature's std (white, independent residuals) and the sandwich's from
    # the windows' own scores (residuals correlated within a window, closed loop, misfit)
    scores = _window_scores(model, z, theta)[:, free]
    sandwich = bread @ (scores.T @ scores) @ bread
    std[free] = np.sqrt(np.maximum(np.maximum(np.diag(s2 * bread), np.diag(sandwich)), 0.0))
    # in units of the noise: how much worse the runner-up latency fits (on all windows)
    others = sorted(v for k, v in costs.items() if k != lat and k in fits)
    margin = (others[0] - costs[lat]) / max(s2, 1e-30) if others else float("inf")
    dyn = Dynamics(
        gain=np.exp(theta[:C]), tau_s=np.exp(theta[C:2 * C]), gnet_m_s2=float(theta[2 * C] * GNET_SCALE),
        drag_lin_1_s=float(np.exp(theta[2 * C + 1]) * model.lin0),
        drag_quad_1_m=float(np.exp(theta[2 * C + 1]) * model.quad0), latency_frames=int(lat), noise_m=noise_m,
    )
    rel_std = {"gain": std[:C], "tau": std[C:2 * C] if tau_identified else np.full(C, np.nan),
               "gnet": np.array([std[2 * C] * GNET_SCALE / abs(dyn.gnet_m_s2)]), "drag": np.array([std[2 * C + 1]])}
    sim = model.simulate(z[None], theta[None])[0]
    resid = sim - model.meas
    excited = data.excitation is not None and bool(np.any(np.abs(data.excitation) > 1e-6))
    return FitResult(dynamics=dyn, rel_std=rel_std, latency_cost=costs, latency_margin=float(margin),
                     noise_m=noise_m, n_windows=len(windows.start),
                     duration_s=float(len(windows.start) * steps * scn.control_period_s), excited=excited,
                     tau_identified=tau_identified,
                     t_s=model.t, resid_m=resid, meas_m=model.meas, sim_m=sim)


def check_identifiable(fit: FitResult, path: str) -> None:
    """Refuse when the log did not pin down the field gains or the net weight."""
    worst = int(np.argmax(fit.rel_std["gain"]))
    if fit.rel_std["gain"][worst] > MAX_REL_STD:
        raise IdentificationError(
            f"{path}: unexcited: the field gain of coil {worst} is only known within "
            f"+-{fit.rel_std['gain'][worst]:.0%} "
            f"(need < {MAX_REL_STD:.0%}); record a run with `--excite`, or a longer one")
    if fit.rel_std["gnet"][0] > MAX_REL_STD:
        raise IdentificationError(
            f"{path}: unexcited: the net weight is only known within +-{fit.rel_std['gnet'][0]:.0%}; "
            f"record a run with `--excite`")
