"""`pentabot identify`'s work: a log in, the rig's parameters with uncertainties, a residual
figure and a scenario file out.

The fit (fit.py) gives the identifiable constants (rig.Dynamics); the scenario file needs
physical values, which take two anchors the motion cannot give (rig.py): the ball's mass
and the coils' resistance. Weigh the ball and measure R (`--ball-mass-kg`, `--coil-r-ohm`);
without them the nominal values stand in, and the file is still dynamically the identified
rig (a controller sees the same duty-to-motion map), with the anchors' errors moved into
k_scale and L.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pentabot.errors import UsageError
from pentabot.ident.fit import FitResult, check_identifiable, identify_dynamics
from pentabot.ident.log_data import load_ident_data
from pentabot.ident.rig import Dynamics, RigParams
from pentabot.model.scenario import GRAVITY_M_S2, Scenario


@dataclass
class Identification:
    """Everything `pentabot identify` reports."""

    fit: FitResult
    params: RigParams               # physical values for the scenario file (with the anchors)
    ball_density_kg_m3: float
    warnings: list[str]
    anchors: str                    # which anchors were used, in words

    def scenario(self, nominal: Scenario) -> Scenario:
        """The identified rig as a scenario (what the file holds)."""
        return self.params.scenario(nominal, self.ball_density_kg_m3)


def to_physical(nominal: Scenario, dyn: Dynamics, ball_mass_kg: float | None = None,
                coil_r_ohm: np.ndarray | float | None = None) -> tuple[RigParams, float, list[str]]:
    """Physical parameters (and the ball density) that reproduce `dyn` with the given anchors."""
    warnings: list[str] = []
    c = nominal.n_coils
    mass = float(ball_mass_kg) if ball_mass_kg is not None else nominal.ball_mass_kg
    r = np.broadcast_to(np.asarray(coil_r_ohm if coil_r_ohm is not None else nominal.coil_r_each_ohm, float),
                        (c,)).copy()
    rho_f = nominal.fluid.density_kg_m3
    m_pay, v_pay = nominal.payload_mass_kg, nominal.payload_volume_m3
    m_tot = mass + m_pay
    a = dyn.gnet_m_s2 / GRAVITY_M_S2
    # gnet = (M - rho_f V) g / (M + rho_f V / 2): the ball's volume that gives it with this mass
    v_ball = m_tot * (1.0 - a) / (rho_f * (1.0 + a / 2.0)) - v_pay if rho_f > 1.0 and a < 1.0 else float("nan")
    density = mass / v_ball if v_ball > 0 else float("nan")
    if not (math.isfinite(density) and 500.0 <= density <= 25000.0):
        density = nominal.ball_density_kg_m3
        warnings.append(f"the net weight ({dyn.gnet_m_s2:.3f} m/s^2 per effective mass) cannot be represented by the "
                        f"ball's density in this fluid; the nominal density is kept and k_scale absorbs the difference")
    ms = nominal.with_overrides(ball_mass_kg=mass, ball_density_kg_m3=density)
    m_eff = ms.effective_mass_kg
    if not math.isclose(ms.net_weight_n / m_eff, dyn.gnet_m_s2, rel_tol=1e-6):
        # the weight could not be matched exactly: scale the gains so the hold duty is right
        gains = dyn.gain * (ms.net_weight_n / m_eff) / dyn.gnet_m_s2
    else:
        gains = dyn.gain
    k_scale = gains * m_eff * r / (nominal.k * nominal.supply_v)
    # the file's drag per effective mass must be the identified one
    drag_scale = dyn.drag_lin_1_s / (ms.linear_drag_n_s_m / m_eff) if ms.linear_drag_n_s_m > 0 else 1.0
    params = RigParams(k_scale=k_scale, coil_r_ohm=r, coil_l_h=dyn.tau_s * r, ball_mass_kg=mass,
                       drag_scale=float(drag_scale), latency_frames=int(dyn.latency_frames), noise_m=float(dyn.noise_m))
    return params, float(density), warnings


# What a plain log's estimates may be off by beyond their statistical uncertainty (measured
# on synthetic rigs: without excitation the target moves and the controller's own noise are
# all the fit has, and the closed loop biases it): added in quadrature to what it states.
SYSTEMATIC_REL = {"gain": 0.05, "gnet": 0.05, "tau": 0.5, "drag": 0.3}


def widened(fit: FitResult) -> FitResult:
    """`fit` with SYSTEMATIC_REL added (in quadrature) to its uncertainties."""
    rel = {k: np.sqrt(np.asarray(v) ** 2 + SYSTEMATIC_REL.get(k, 0.0) ** 2) for k, v in fit.rel_std.items()}
    return dataclasses.replace(fit, rel_std=rel)


def identify_log(log_path: str | Path, nominal: Scenario, ball_mass_kg: float | None = None,
                 coil_r_ohm: list[float] | float | None = None, progress=None) -> Identification:
    """Identify the rig that made `log_path` (a run on `nominal`'s geometry); a plain log's
    (no excitation) uncertainties are widened by SYSTEMATIC_REL."""
    data = load_ident_data(log_path, nominal.dim, nominal.n_coils)
    fit = identify_dynamics(nominal, data, progress=progress)
    check_identifiable(fit, str(log_path))
    if not fit.excited:
        fit = widened(fit)
    if coil_r_ohm is not None and np.size(coil_r_ohm) not in (1, nominal.n_coils):
        raise UsageError(f"--coil-r-ohm needs 1 or {nominal.n_coils} values, got {np.size(coil_r_ohm)}")
    r_ohm = None if coil_r_ohm is None else np.asarray(coil_r_ohm, dtype=float)
    params, density, warnings = to_physical(nominal, fit.dynamics, ball_mass_kg, r_ohm)
    if not fit.excited:
        warnings.append("no excitation in this log (a plain run): the estimates rest on the target moves and the "
                        "controller's own noise, so they may be biased; the uncertainties include "
                        + ", ".join(f"{v:.0%} ({k})" for k, v in SYSTEMATIC_REL.items())
                        + "; prefer `pentabot run --excite`")
    if not fit.tau_identified:
        warnings.append("the coils' time constant L/R was not identifiable from this log (its fit ran to zero: under "
                        "feedback the camera noise in the duties biases it); the nominal L/R is kept")
    if fit.latency_margin < 25.0:
        warnings.append(f"the latency is only weakly determined ({fit.latency_frames_text()})")
    given = [w for w, v in (("ball mass", ball_mass_kg), ("coil R", coil_r_ohm)) if v is not None]
    anchors = ("measured " + " and ".join(given) if given else "") + \
        ("; " if given and len(given) < 2 else "") + \
        ("nominal " + " and ".join(w for w in ("ball mass", "coil R") if w not in given) if len(given) < 2 else "")
    return Identification(fit=fit, params=params, ball_density_kg_m3=density, warnings=warnings, anchors=anchors)


def report(ident: Identification, nominal: Scenario) -> str:
    """The estimates with their uncertainties (1 sigma), as a table."""
    fit, p, dyn = ident.fit, ident.params, ident.fit.dynamics
    rs = fit.rel_std
    lines = [f"identified from {fit.duration_s:.1f} s of hold in {fit.n_windows} windows "
             f"({'with' if fit.excited else 'without'} excitation); anchors: {ident.anchors}",
             f"  {'parameter':<28}{'estimate':>14}{'+- (1 sigma)':>16}{'nominal':>12}"]

    def row(name: str, value: float, rel: float | None, nom: float, fmt: str = "{:.4g}") -> None:
        unc = f"{rel:.2%}" if rel is not None and np.isfinite(rel) else "-"
        lines.append(f"  {name:<28}{fmt.format(value):>14}{unc:>16}{fmt.format(nom):>12}")

    for i in range(nominal.n_coils):
        row(f"coil {i} k_scale", p.k_scale[i], rs["gain"][i], 1.0, "{:.3f}")
    for i in range(nominal.n_coils):
        tau_unc = rs["tau"][i] if fit.tau_identified else None
        row(f"coil {i} tau = L/R, ms", dyn.tau_s[i] * 1e3, tau_unc, nominal.coil_tau_each_s[i] * 1e3, "{:.3f}")
        row(f"coil {i} L, mH (R {p.coil_r_ohm[i]:.3g} ohm)", p.coil_l_h[i] * 1e3, tau_unc,
            nominal.coil_l_each_h[i] * 1e3, "{:.2f}")
    nom_gnet = nominal.net_weight_n / nominal.effective_mass_kg
    row("net weight / eff. mass, m/s^2", dyn.gnet_m_s2, rs["gnet"][0], nom_gnet, "{:.4f}")
    m_eff = p.ball_mass_kg + nominal.payload_mass_kg + 0.5 * nominal.fluid.density_kg_m3 * (
        p.ball_mass_kg / ident.ball_density_kg_m3 + nominal.payload_volume_m3)
    row("net weight, mN", dyn.gnet_m_s2 * m_eff * 1e3, rs["gnet"][0], nominal.net_weight_n * 1e3, "{:.4f}")
    row("drag factor (drag_scale)", p.drag_scale, rs["drag"][0], 1.0, "{:.3f}")
    lines.append(f"  {'camera latency, frames':<28}{dyn.latency_frames:>14d}   {fit.latency_frames_text():>19}"
                 f"{nominal.camera.latency_frames:>12d}")
    row("camera noise, mm", dyn.noise_m * 1e3, None, nominal.camera.noise_m * 1e3, "{:.3f}")
    lines += [f"warning: {w}" for w in ident.warnings]
    return "\n".join(lines)


def plot_residuals(fit: FitResult, path: str | Path) -> Path:
    """Residual figure: measured vs fitted positions (first windows), residuals over time, histogram."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    dim = fit.meas_m.shape[-1]
    names = "xyz" if dim == 3 else "xy"
    fig, axes = plt.subplots(3, 1, figsize=(10, 9))
    n_show = min(6, fit.meas_m.shape[0])
    offset = np.mean(fit.meas_m[:n_show], axis=(0, 1))  # each axis about its mean: one scale for all
    for a in range(dim):
        for w in range(n_show):
            lab_m = f"measured {names[a]}" if w == 0 else None
            lab_s = f"model {names[a]}" if w == 0 else None
            axes[0].plot(fit.t_s[w], (fit.meas_m[w, :, a] - offset[a]) * 1e3, ".", ms=3, color=f"C{a}", label=lab_m)
            axes[0].plot(fit.t_s[w], (fit.sim_m[w, :, a] - offset[a]) * 1e3, "-", lw=1.2, color=f"C{a}", label=lab_s)
    axes[0].set_ylabel("position about its mean, mm")
    axes[0].set_title("measured positions and the identified model simulated from each window's start")
    axes[0].legend(fontsize=8, ncol=2 * dim)
    for a in range(dim):
        axes[1].plot(fit.t_s.ravel(), fit.resid_m[:, :, a].ravel() * 1e3, ".", ms=1.5, color=f"C{a}", label=names[a])
    axes[1].set_ylabel("model - measured, mm")
    axes[1].set_xlabel("time, s")
    axes[1].legend(fontsize=8)
    axes[2].hist(fit.resid_m.reshape(-1, dim) * 1e3, bins=60, label=list(names), histtype="step")
    axes[2].set_xlabel(f"residual, mm (rms {np.sqrt(np.mean(fit.resid_m**2)) * 1e3:.3f} mm)")
    axes[2].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def write_outputs(ident: Identification, nominal: Scenario, out: str | Path, log_path: str | Path,
                  plot_path: str | Path | None = None) -> tuple[Path, Path | None]:
    """Write the scenario file (with the report as its header) and the residual figure."""
    header = (f"Identified by `pentabot identify` from {log_path} (nominal scenario {nominal.name}).\n"
              + report(ident, nominal))
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    scn_path = ident.scenario(nominal).save(out, header=header)
    fig = plot_residuals(ident.fit, plot_path) if plot_path else None
    return scn_path, fig
