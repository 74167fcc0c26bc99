"""A rig's hidden physical parameters, what of them the motion reveals, and seeded synthetic rigs.

`RigParams` is what differs between a real rig and its nominal scenario: per-coil field gain
(k_scale), resistance and inductance, the ball's mass (its size kept: the camera and the
calipers see it), a drag factor, camera latency and noise.

The ball's motion does not reveal all of them. Its acceleration is

    a = grad |sum_i gain_i u_i b_i(x)| - gnet e_z - drag(v) / m_eff,   u_i' = (duty_i - u_i) / tau_i

with u the coil current in units of V/R (what the duty would drive in steady state) and

    gain_i = k k_scale_i V / (R_i m_eff),  tau_i = L_i / R_i,  gnet = W / m_eff,

so a heavier ball with stronger coils, or a larger R with a larger k_scale, move the ball
alike. `Dynamics` holds these identifiable combinations; identification estimates them and
the scenario it writes turns them back into physical values with the anchors a person can
measure (the ball's mass on a scale, R with an ohmmeter; the nominal values by default).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from pentabot.model.scenario import Scenario

# The robustness bench's ranges (issue 9): what a synthetic rig may differ by.
RANGES = {
    "k_all": 0.20,        # k on all coils, +-20 %
    "k_coil": 0.10,       # and +-10 % scatter per coil
    "coil_r": 0.20,       # R +-20 % (per coil)
    "coil_l": 0.30,       # L +-30 % (per coil)
    "mass": 0.20,         # ball mass +-20 % (same size)
    "drag": (0.6, 1.5),   # drag factor
    "latency_frames": (0, 3),
    "noise_m": (5e-5, 1e-3),
}


@dataclass(frozen=True, eq=False)
class RigParams:
    """A rig's physical parameters beside its nominal scenario (arrays per coil)."""

    k_scale: np.ndarray       # (C,) multiplies the scenario's k per coil
    coil_r_ohm: np.ndarray    # (C,)
    coil_l_h: np.ndarray      # (C,)
    ball_mass_kg: float
    drag_scale: float
    latency_frames: int
    noise_m: float

    @staticmethod
    def nominal(scn: Scenario) -> RigParams:
        """The scenario's own values."""
        c = scn.n_coils
        return RigParams(np.ones(c), np.full(c, scn.coil_r_ohm), np.full(c, scn.coil_l_h), scn.ball_mass_kg, 1.0,
                         int(scn.camera.latency_frames), float(scn.camera.noise_m))

    def scenario(self, scn: Scenario, ball_density_kg_m3: float | None = None) -> Scenario:
        """The rig as a scenario: `scn` with these per-coil k_scale, R, L, this ball mass (at the
        nominal ball volume unless a density is given), drag factor and camera."""
        density = ball_density_kg_m3 if ball_density_kg_m3 is not None else self.ball_mass_kg / scn.ball_volume_m3
        return scn.with_overrides(
            ball_mass_kg=float(self.ball_mass_kg), ball_density_kg_m3=float(density),
            coil_k_scale=np.asarray(self.k_scale, float) * scn.coil_k_scale,
            coil_r_ohm_by_coil=np.asarray(self.coil_r_ohm, float), coil_l_h_by_coil=np.asarray(self.coil_l_h, float),
            fluid__drag_scale=float(self.drag_scale) * scn.fluid.drag_scale,
            camera__latency_frames=int(self.latency_frames), camera__noise_m=float(min(self.noise_m, 0.01)))


@dataclass(frozen=True, eq=False)
class Dynamics:
    """The identifiable constants of a rig's motion (see the module docstring)."""

    gain: np.ndarray          # (C,) k k_scale V / (R m_eff), m/s^2 per unit of the dipole kernel (m^-3 ... lumped)
    tau_s: np.ndarray         # (C,) L / R
    gnet_m_s2: float          # net weight / effective mass
    drag_lin_1_s: float       # linear drag / effective mass
    drag_quad_1_m: float      # quadratic drag / effective mass
    latency_frames: int
    noise_m: float


def scenario_dynamics(rig: Scenario, reference: Scenario | None = None) -> Dynamics:
    """The identifiable constants of the rig scenario `rig`; the field gains are relative to
    `reference`'s coil field rows (its k_scale), which the identification model uses."""
    ref = reference if reference is not None else rig
    m_eff = rig.effective_mass_kg
    rel = rig.coil_k_scale / ref.coil_k_scale
    gain = rig.k * rel * rig.supply_v / (rig.coil_r_each_ohm * m_eff)
    return Dynamics(
        gain=gain, tau_s=rig.coil_tau_each_s.copy(), gnet_m_s2=rig.net_weight_n / m_eff,
        drag_lin_1_s=rig.linear_drag_n_s_m / m_eff, drag_quad_1_m=rig.quadratic_drag_n_s2_m2 / m_eff,
        latency_frames=int(rig.camera.latency_frames), noise_m=float(rig.camera.noise_m),
    )


def dynamics_of(scn: Scenario, params: RigParams) -> Dynamics:
    """The identifiable constants of the rig `params` beside the nominal scenario `scn`."""
    return scenario_dynamics(params.scenario(scn), scn)


def draw_rig(scn: Scenario, seed: int) -> RigParams:
    """A synthetic rig drawn (seeded) from the bench's ranges around the nominal scenario."""
    rng = np.random.default_rng(seed)
    c = scn.n_coils
    u = lambda half, n=None: 1.0 + rng.uniform(-half, half, n)  # noqa: E731
    lo, hi = RANGES["drag"]
    lat_lo, lat_hi = RANGES["latency_frames"]
    n_lo, n_hi = RANGES["noise_m"]
    return RigParams(
        k_scale=u(RANGES["k_all"]) * u(RANGES["k_coil"], c),
        coil_r_ohm=scn.coil_r_ohm * u(RANGES["coil_r"], c),
        coil_l_h=scn.coil_l_h * u(RANGES["coil_l"], c),
        ball_mass_kg=scn.ball_mass_kg * float(u(RANGES["mass"])),
        drag_scale=float(math.exp(rng.uniform(math.log(lo), math.log(hi)))),
        latency_frames=int(rng.integers(lat_lo, lat_hi + 1)),
        noise_m=float(rng.uniform(n_lo, n_hi)),
    )


def relative_errors(est: Dynamics, true: Dynamics) -> dict[str, np.ndarray]:
    """Per-parameter relative error (latency: error in frames; noise: relative)."""
    return {
        "gain": np.asarray(est.gain) / np.asarray(true.gain) - 1.0,
        "tau": np.asarray(est.tau_s) / np.asarray(true.tau_s) - 1.0,
        "gnet": np.array([est.gnet_m_s2 / true.gnet_m_s2 - 1.0]),
        "drag": np.array([est.drag_lin_1_s / true.drag_lin_1_s - 1.0]),
        "latency": np.array([est.latency_frames - true.latency_frames], float),
        "noise": np.array([est.noise_m / true.noise_m - 1.0]),
    }


def replace(params: RigParams, **kw) -> RigParams:
    """A copy of `params` with fields replaced."""
    return dataclasses.replace(params, **kw)
