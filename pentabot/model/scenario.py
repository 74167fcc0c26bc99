"""Scenario files: the rig's geometry, physics constants, sensor, episode and reward settings,
loaded from TOML and validated (unknown/missing keys, wrong types, impossible geometry).

A scenario is the one description of a rig that the physics, the envs, the controllers, the
analysis and the host share. SI units everywhere (m, s, A, kg, N, ohm, H, V).
Geometry conventions (docs/COMMON): positions are D-vectors, gravity along -(last axis).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from pentabot.config import Field, load_file, validate
from pentabot.errors import ConfigError

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"
BUILTIN_SCENARIOS = ("2d", "3d", "transport")
TIMING_REL_TOL = 1e-6   # periods and frame rates that differ by less are the same (a file's rounding)


def same_timing(a: float, b: float) -> bool:
    """Whether two control periods (or two camera rates) are the same one: a policy runs only at
    the period it was trained at, and a NaN (unknown) matches nothing."""
    return math.isclose(float(a), float(b), rel_tol=TIMING_REL_TOL)


def at_period(scenario: Scenario, period_s: float, fps: float | None = None,
              latency_ms: float | None = None) -> Scenario:
    """The rig run at another control period, as `pentabot hil` and `pentabot demo --period-ms`
    run it: the camera at `fps` (default one frame per period) with `latency_ms` from exposure to
    delivery (default the scenario's latency in frames, at the new rate). The camera's rate and
    latency are the rig's for the host too: its tracker's gains and the baselines' latency
    predictor are tuned from them (a 1000 fps camera read as a 100 fps one filters ten frames as one)."""
    scn = scenario.with_overrides(control_period_s=float(period_s))
    fps = float(fps or 1.0 / period_s)
    if latency_ms is None:
        latency_ms = 1e3 * scn.camera.latency_frames / fps
    return scn.with_overrides(camera__fps=fps, camera__latency_frames=max(0, round(latency_ms * fps / 1e3)))


GRAVITY_M_S2 = 9.81

# Fluid presets: the paper's mineral oil and plain air (SPEC §2).
FLUID_PRESETS: dict[str, dict[str, float]] = {
    "oil": {"density_kg_m3": 850.0, "viscosity_pa_s": 0.03, "drag_coeff": 0.5},
    "air": {"density_kg_m3": 1.2, "viscosity_pa_s": 1.8e-5, "drag_coeff": 0.5},
}


@dataclass(frozen=True)
class Fluid:
    """The medium in the box: buoyancy, added mass and drag come from these."""

    medium: str = "oil"  # "oil", "air" or "custom" (a preset name or custom values)
    density_kg_m3: float = 850.0
    viscosity_pa_s: float = 0.03
    drag_coeff: float = 0.5
    drag_scale: float = 1.0  # multiplies both drag terms (empirical sphere drag is 15-36 % above the formula's)

    @staticmethod
    def preset(medium: str) -> Fluid:
        """The named preset ("oil" or "air")."""
        if medium not in FLUID_PRESETS:
            raise ConfigError(f"unknown fluid medium {medium!r}; use one of {sorted(FLUID_PRESETS)} or 'custom'")
        return Fluid(medium=medium, **FLUID_PRESETS[medium])


@dataclass(frozen=True)
class FieldSettings:
    """Which coil field model the physics uses (pentabot.model.field / coil_field) and the
    finite coil's winding: "dipole" (the point dipole, the fast default) or "finite" (each coil
    a thick solenoid, its multipole series to order 5; same far field, so k keeps its meaning)."""

    model: str = "dipole"
    coil_inner_radius_m: float = 0.005
    coil_outer_radius_m: float = 0.015
    coil_length_m: float = 0.04

    @property
    def shape(self):
        """The winding as a coil_field.CoilShape."""
        from pentabot.model.coil_field import CoilShape

        return CoilShape(self.coil_inner_radius_m, self.coil_outer_radius_m, self.coil_length_m)


@dataclass(frozen=True)
class CameraSettings:
    """State-level camera model (sim/sensor.py): frame rate, latency, position noise, dropped
    frames and outlier detections."""

    fps: float = 100.0
    latency_frames: int = 1
    noise_m: float = 2e-4  # std of Gaussian position noise per axis
    velocity_smoothing: float = 0.0  # exponential smoothing of the finite-difference velocity, 0 = none
    drop_prob: float = 0.0  # probability that a frame is lost (no detection: the last one is held)
    outlier_prob: float = 0.0  # probability that a detection is a false one, uniform over the workspace
    # The deployed pipeline (host, closed-loop bench) tracks the ball with model.estimator.BallTracker
    # (gated alpha-beta filter); False feeds the raw detections and the finite-difference velocity.
    tracker: bool = True
    tracker_accel_m_s2: float = 5.0  # std of the acceleration the tracker does not know (smoothing vs lag)


@dataclass(frozen=True)
class EpisodeSettings:
    """How an env episode runs: length, targets, starts, termination."""

    max_time_s: float = 10.0
    target_mode: str = "random"  # "random" (multi-target switching) or "path" (continuous reference)
    target_dwell_s: tuple[float, float] = (1.5, 3.0)  # uniform dwell range between target switches
    target_margin: float = 0.8  # targets lie in this inner fraction of the workspace (per axis)
    start_margin: float = 0.6  # starts lie in this inner fraction of the workspace (per axis)
    start_speed_m_s: float = 0.0  # std of the random start velocity per axis
    min_power_start_frac: float = 0.5  # resets at the minimum-power hold (the bench's start), not the smooth branch
    terminate_on_contact: bool = True
    path_waypoints_m: tuple[tuple[float, ...], ...] = ()  # closed loop visited in order (target_mode="path")
    path_leg_s: float = 3.0  # time for one leg between consecutive waypoints


@dataclass(frozen=True)
class RewardSettings:
    """r = alpha exp(-e_p^2/(2 sigma_p^2) - v^2/(2 sigma_v^2)); units in sim/reward.py."""

    alpha: float = 1.0
    sigma_p: float = 0.15  # position error normalized by the workspace extent per axis
    sigma_v_mm_s: float = 50.0  # ball speed in mm/s
    band_bonus: float = 0.0  # added while every axis is within band_frac of its extent (the bench's time in band)
    band_frac: float = 0.05
    duty_rate_cost: float = 0.0  # minus this times sum over coils of (duty change per period)^2 (smooth drive)
    duty_rate_in_band: bool = False  # charge duty_rate_cost only while in the band (smooth holds, fast moves)
    duty_rate_settle_s: float = 0.0  # ... and only once the ball has stayed in it this long (free braking at entry)


@dataclass(frozen=True)
class RemapSettings:
    """Action remapping (SPEC §5): duty = action * min(d_m^2, 1)."""

    enabled: bool = True
    reference_distance_m: float = 0.0  # d_m = |ball - coil| / this; 0 = each coil's distance to the workspace centre


@dataclass(frozen=True, eq=False)  # eq=False: array fields; two scenarios are equal only if identical
class Scenario:
    """One rig: coils, ball, fluid, drive electronics, workspace, timing, camera, episode."""

    name: str
    dim: int
    coil_centers_m: np.ndarray  # (C, D)
    coil_axes: np.ndarray  # (C, D) unit vectors
    polarity: np.ndarray  # (C,) +1/-1: preferred sign of each coil's current
    k: float  # J m^3 / A: lumps ball moment, mu0/4pi and coil moment per ampere
    ball_mass_kg: float
    ball_density_kg_m3: float
    payload_mass_kg: float
    payload_density_kg_m3: float
    fluid: Fluid
    coil_r_ohm: float
    coil_l_h: float
    supply_v: float
    current_limit_a: float  # |I| cap (<= supply_v / coil_r_ohm): the driver caps |duty| at limit*R/V
    workspace_center_m: np.ndarray  # (D,)
    workspace_size_m: np.ndarray  # (D,) full extent; the ball's centre stays inside this box
    keepout_radius_m: float
    walls: bool
    control_period_s: float
    substep_s: float
    camera: CameraSettings = field(default_factory=CameraSettings)
    episode: EpisodeSettings = field(default_factory=EpisodeSettings)
    reward: RewardSettings = field(default_factory=RewardSettings)
    remap: RemapSettings = field(default_factory=RemapSettings)
    source: str = ""  # the file it was loaded from
    field_model: FieldSettings = field(default_factory=FieldSettings)
    # Per-coil plant parameters ([[coils]] k_scale, coil_r_ohm, coil_l_h, octupole_m2); None on
    # construction = the defaults: gain 1, the [driver] R and L (NaN), the field model's octupole (NaN).
    # Typed as the (C,) arrays __post_init__ always makes of them (None is only the constructor's default).
    coil_k_scale: np.ndarray = None  # type: ignore[assignment]  # (C,) multiplies k for that coil (its field gain)
    coil_r_ohm_by_coil: np.ndarray = None  # type: ignore[assignment]  # (C,) NaN = driver.coil_r_ohm
    coil_l_h_by_coil: np.ndarray = None  # type: ignore[assignment]  # (C,) NaN = driver.coil_l_h
    coil_octupole_m2: np.ndarray = None  # type: ignore[assignment]  # (C,) NaN = from the field model (0: dipole)

    def __post_init__(self) -> None:
        c = int(np.shape(self.coil_centers_m)[0])
        for name, default in (("coil_k_scale", 1.0), ("coil_r_ohm_by_coil", np.nan), ("coil_l_h_by_coil", np.nan),
                              ("coil_octupole_m2", np.nan)):
            value = getattr(self, name)
            arr = np.full(c, default) if value is None else np.asarray(value, dtype=float).reshape(-1)
            if arr.shape != (c,):
                raise ConfigError(f"scenario '{self.name}': '{name}' needs one value per coil ({c}), "
                                  f"got {arr.shape[0]}")
            object.__setattr__(self, name, arr)

    # ---- derived quantities (one place for each) ----
    @property
    def n_coils(self) -> int:
        """Number of coils C."""
        return int(self.coil_centers_m.shape[0])

    @property
    def ball_volume_m3(self) -> float:
        """Ball volume from its mass and density."""
        return self.ball_mass_kg / self.ball_density_kg_m3

    @property
    def ball_radius_m(self) -> float:
        """Ball radius from its volume."""
        return (3.0 * self.ball_volume_m3 / (4.0 * math.pi)) ** (1.0 / 3.0)

    @property
    def payload_volume_m3(self) -> float:
        """Payload volume (0 without payload)."""
        return self.payload_mass_kg / self.payload_density_kg_m3 if self.payload_mass_kg > 0 else 0.0

    @property
    def payload_radius_m(self) -> float:
        """Payload radius, modelled as a sphere rigidly attached to the ball (0 without payload)."""
        return (3.0 * self.payload_volume_m3 / (4.0 * math.pi)) ** (1.0 / 3.0)

    @property
    def total_mass_kg(self) -> float:
        """Ball plus payload mass."""
        return self.ball_mass_kg + self.payload_mass_kg

    @property
    def effective_mass_kg(self) -> float:
        """Inertia including the fluid's added mass (1/2 rho_f V for a sphere)."""
        return self.total_mass_kg + 0.5 * self.fluid.density_kg_m3 * (self.ball_volume_m3 + self.payload_volume_m3)

    @property
    def net_weight_n(self) -> float:
        """Gravity minus buoyancy on ball and payload, in N (positive = pulls down)."""
        displaced = self.fluid.density_kg_m3 * (self.ball_volume_m3 + self.payload_volume_m3)
        return (self.total_mass_kg - displaced) * GRAVITY_M_S2

    @property
    def linear_drag_n_s_m(self) -> float:
        """Stokes drag coefficient 6 pi mu R summed over ball and payload, times fluid.drag_scale (N per m/s)."""
        radii = self.ball_radius_m + self.payload_radius_m
        return 6.0 * math.pi * self.fluid.viscosity_pa_s * radii * self.fluid.drag_scale

    @property
    def quadratic_drag_n_s2_m2(self) -> float:
        """Quadratic drag 1/2 rho_f C_d A summed over ball and payload, times fluid.drag_scale (N per (m/s)^2)."""
        area = math.pi * (self.ball_radius_m**2 + self.payload_radius_m**2)
        return 0.5 * self.fluid.density_kg_m3 * self.fluid.drag_coeff * area * self.fluid.drag_scale

    @property
    def coil_r_each_ohm(self) -> np.ndarray:
        """Each coil's resistance (C,): its own [[coils]] coil_r_ohm, else the driver's."""
        return np.where(np.isnan(self.coil_r_ohm_by_coil), self.coil_r_ohm, self.coil_r_ohm_by_coil)

    @property
    def coil_l_each_h(self) -> np.ndarray:
        """Each coil's inductance (C,): its own [[coils]] coil_l_h, else the driver's."""
        return np.where(np.isnan(self.coil_l_h_by_coil), self.coil_l_h, self.coil_l_h_by_coil)

    @property
    def coil_tau_each_s(self) -> np.ndarray:
        """Each coil's time constant L / R (C,), s."""
        return self.coil_l_each_h / self.coil_r_each_ohm

    @property
    def amp_per_duty_each(self) -> np.ndarray:
        """Steady-state current per unit duty of each coil (C,): supply_v / R_i, A."""
        return self.supply_v / self.coil_r_each_ohm

    @property
    def max_duty_each(self) -> np.ndarray:
        """The driver's |duty| cap per coil (C,) that keeps its current within current_limit_a."""
        return np.minimum(1.0, self.current_limit_a / self.amp_per_duty_each)

    @cached_property
    def field_coef(self) -> np.ndarray:
        """The coils' field series rows (C, L) for coil_field.MULTIPOLE_ORDERS (pentabot.model.field):
        (1, 0, 0) per coil for the dipole, the winding's coefficients for the finite coil; each
        row times the coil's k_scale, and a coil's own octupole_m2 replacing the model's. The
        finite series drops its l = 5 term where that changes the field in the workspace by less
        than field.SERIES_TOLERANCE (0.5 %)."""
        from pentabot.model.coil_field import MULTIPOLE_ORDERS, multipole_coefficients

        if self.field_model.model == "finite":
            row = multipole_coefficients(self.field_model.shape)
        else:
            row = np.zeros(len(MULTIPOLE_ORDERS))
            row[0] = 1.0
        coef = np.tile(row, (self.n_coils, 1))
        own = ~np.isnan(self.coil_octupole_m2)
        coef[own, 1] = self.coil_octupole_m2[own]
        coef *= self.coil_k_scale[:, None]
        if self.field_model.model == "finite":
            from pentabot.model.field import truncate_series

            axes = [np.linspace(-1.0, 1.0, 5)] * self.dim
            unit = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, self.dim)
            points = self.workspace_center_m + unit * self.workspace_half_m
            coef = truncate_series(coef, self.coil_centers_m, self.coil_axes, points)
        return coef

    @property
    def max_current_a(self) -> float:
        """Steady-state current at full duty: supply_v / coil_r_ohm."""
        return self.supply_v / self.coil_r_ohm

    @property
    def max_duty(self) -> float:
        """The driver's |duty| cap that keeps the steady-state current within current_limit_a."""
        return min(1.0, self.current_limit_a / self.max_current_a)

    @property
    def workspace_half_m(self) -> np.ndarray:
        """Half extents of the workspace box (D,)."""
        return 0.5 * self.workspace_size_m

    @property
    def workspace_lo_m(self) -> np.ndarray:
        """Lower corner of the workspace box (D,)."""
        return self.workspace_center_m - 0.5 * self.workspace_size_m

    @property
    def workspace_hi_m(self) -> np.ndarray:
        """Upper corner of the workspace box (D,)."""
        return self.workspace_center_m + 0.5 * self.workspace_size_m

    @property
    def substeps(self) -> int:
        """Number of physics sub-steps per control period."""
        return int(round(self.control_period_s / self.substep_s))

    @cached_property
    def remap_reference_m(self) -> np.ndarray:
        """Per-coil normalizing distance of the remap weight (C,)."""
        if self.remap.reference_distance_m > 0:
            return np.full(self.n_coils, self.remap.reference_distance_m)
        return np.linalg.norm(self.coil_centers_m - self.workspace_center_m, axis=1)

    def with_overrides(self, check: bool = True, **kw: Any) -> Scenario:
        """A modified, re-checked copy (`check=False`: without the geometry and reachability
        checks, for plants that are meant to be infeasible, as the robustness bench builds).

        Top-level fields by name (`coil_r_ohm=25.0`); nested settings by `group__key`
        (`camera__noise_m=1e-3`, `fluid__viscosity_pa_s=0.0`) or a whole dataclass;
        `fluid="air"` selects a preset.
        """
        top: dict[str, Any] = {}
        nested: dict[str, dict[str, Any]] = {}
        for key, value in kw.items():
            if "__" in key:
                group, sub = key.split("__", 1)
                nested.setdefault(group, {})[sub] = value
            else:
                top[key] = value
        names = {f.name for f in dataclasses.fields(self)}
        for key in list(top) + list(nested):
            if key not in names:
                raise ConfigError(f"with_overrides: unknown scenario field '{key}' (known: {', '.join(sorted(names))})")
        if isinstance(top.get("fluid"), str):
            top["fluid"] = Fluid.preset(top["fluid"])
        for key in ("coil_centers_m", "coil_axes", "polarity", "workspace_center_m", "workspace_size_m", "coil_k_scale",
                    "coil_r_ohm_by_coil", "coil_l_h_by_coil", "coil_octupole_m2"):
            if key in top:
                top[key] = np.asarray(top[key], dtype=float)
        if "coil_axes" in top:
            top["coil_axes"] = _unit_rows(top["coil_axes"], "coil_axes")
        # another coil set: per-coil defaults
        if "coil_centers_m" in top and len(top["coil_centers_m"]) != self.n_coils:
            for key in ("coil_k_scale", "coil_r_ohm_by_coil", "coil_l_h_by_coil", "coil_octupole_m2"):
                top.setdefault(key, None)
        out = dataclasses.replace(self, **top)
        for group, subs in nested.items():
            old = getattr(out, group)
            if not dataclasses.is_dataclass(old) or isinstance(old, type):
                raise ConfigError(f"with_overrides: '{group}' has no sub-settings")
            sub_names = {f.name for f in dataclasses.fields(old)}
            bad = set(subs) - sub_names
            if bad:
                raise ConfigError(
                    f"with_overrides: unknown key(s) {sorted(bad)} in '{group}' (known: {sorted(sub_names)})"
                )
            if group == "fluid" and "medium" not in subs:
                subs = {**subs, "medium": "custom"}
            out = dataclasses.replace(out, **{group: dataclasses.replace(old, **subs)})
        if check:
            check_geometry(out, where="with_overrides")
        return out

    def describe(self) -> str:
        """A one-paragraph human summary (for logs and model cards)."""
        return (
            f"scenario {self.name}: {self.dim}D, {self.n_coils} coils, k={self.k:g} J m^3/A, "
            f"ball {self.ball_mass_kg * 1e3:.2f} g (R {self.ball_radius_m * 1e3:.2f} mm), payload "
            f"{self.payload_mass_kg * 1e3:.2f} g, fluid {self.fluid.medium}, R {self.coil_r_ohm:g} ohm, "
            f"L {self.coil_l_h * 1e3:g} mH, {self.supply_v:g} V, |I|<={self.current_limit_a:g} A, workspace "
            f"{np.round(self.workspace_size_m * 1e3, 1).tolist()} mm at "
            f"{np.round(self.workspace_center_m * 1e3, 1).tolist()} mm, "
            f"period {self.control_period_s * 1e3:g} ms / substep {self.substep_s * 1e3:g} ms, field "
            f"{self.field_model.model}" + self._describe_plant()
        )

    def _describe_plant(self) -> str:
        parts = []
        if not np.allclose(self.coil_k_scale, 1.0):
            parts.append(f"k_scale {np.round(self.coil_k_scale, 3).tolist()}")
        if not np.all(np.isnan(self.coil_r_ohm_by_coil)):
            parts.append(f"coil R {np.round(self.coil_r_each_ohm, 2).tolist()} ohm")
        if not np.all(np.isnan(self.coil_l_h_by_coil)):
            parts.append(f"coil L {np.round(self.coil_l_each_h * 1e3, 2).tolist()} mH")
        if not np.all(np.isnan(self.coil_octupole_m2)):
            parts.append(f"octupole {self.coil_octupole_m2.tolist()} m^2")
        if self.fluid.drag_scale != 1.0:
            parts.append(f"drag x{self.fluid.drag_scale:g}")
        return (", " + ", ".join(parts)) if parts else ""

    def save(self, path: str | Path, header: str = "") -> Path:
        """Write the scenario as a TOML file every command accepts (`load_scenario(path)`);
        `header` lines become comments at the top (e.g. how it was identified)."""
        from pentabot.config import dumps_toml

        out = Path(path)
        comments = "".join(f"# {line}\n" for line in header.splitlines())
        out.write_text(comments + dumps_toml(self.to_dict()), encoding="utf-8")
        return out

    def to_dict(self) -> dict[str, Any]:
        """The scenario as a scenario-file dict (the schema's layout; `from_dict` reads it back)."""
        coils = []
        for i in range(self.n_coils):
            coil: dict[str, Any] = {"center_m": self.coil_centers_m[i].tolist(), "axis": self.coil_axes[i].tolist(),
                                    "polarity": int(self.polarity[i])}
            if self.coil_k_scale[i] != 1.0:
                coil["k_scale"] = float(self.coil_k_scale[i])
            for key, arr in (("coil_r_ohm", self.coil_r_ohm_by_coil), ("coil_l_h", self.coil_l_h_by_coil),
                             ("octupole_m2", self.coil_octupole_m2)):
                if not np.isnan(arr[i]):
                    coil[key] = float(arr[i])
            coils.append(coil)
        fl, ep = self.fluid, self.episode
        return {
            "name": self.name, "dim": self.dim, "k": self.k, "coils": coils,
            "ball": {"mass_kg": self.ball_mass_kg, "density_kg_m3": self.ball_density_kg_m3},
            "payload": {"mass_kg": self.payload_mass_kg, "density_kg_m3": self.payload_density_kg_m3},
            "fluid": {"medium": "custom", "density_kg_m3": fl.density_kg_m3, "viscosity_pa_s": fl.viscosity_pa_s,
                      "drag_coeff": fl.drag_coeff, "drag_scale": fl.drag_scale},
            "field": dataclasses.asdict(self.field_model),
            "driver": {"coil_r_ohm": self.coil_r_ohm, "coil_l_h": self.coil_l_h, "supply_v": self.supply_v,
                       "current_limit_a": self.current_limit_a},
            "workspace": {"center_m": self.workspace_center_m.tolist(), "size_m": self.workspace_size_m.tolist(),
                          "keepout_radius_m": self.keepout_radius_m, "walls": self.walls},
            "timing": {"control_period_s": self.control_period_s, "substep_s": self.substep_s},
            "camera": dataclasses.asdict(self.camera),
            "episode": {**dataclasses.asdict(ep), "target_dwell_s": list(ep.target_dwell_s),
                        "path_waypoints_m": [list(w) for w in ep.path_waypoints_m]},
            "reward": dataclasses.asdict(self.reward),
            "remap": dataclasses.asdict(self.remap),
        }


# ---------------------------------------------------------------- schema

def _num_list(length: int | None = None, lo: float = -math.inf, hi: float = math.inf):
    def check(value: Any) -> str | None:
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value):
            return "must be a list of numbers"
        if length is not None and len(value) != length:
            return f"must have {length} entries, got {len(value)}"
        if not all(math.isfinite(x) and lo <= x <= hi for x in value):
            return f"entries must be finite and within [{lo}, {hi}]"
        return None

    return check


COIL_SCHEMA = {
    "center_m": Field(list, required=True, doc="coil centre, m", check=_num_list(None, -2.0, 2.0)),
    "axis": Field(list, required=True, doc="coil axis direction (normalized on load)", check=_num_list(None)),
    "polarity": Field(int, default=1, choices=(1, -1), doc="preferred sign of the coil current"),
    "k_scale": Field(float, default=1.0, min=0.05, max=20.0, doc="this coil's field gain: multiplies k (default 1)"),
    "coil_r_ohm": Field(float, default=None, min=0.1, max=1e4,
                        doc="this coil's resistance, ohm (default: driver.coil_r_ohm)"),
    "coil_l_h": Field(float, default=None, min=1e-6, max=10.0,
                      doc="this coil's inductance, H (default: driver.coil_l_h)"),
    "octupole_m2": Field(float, default=None, min=-0.01, max=0.01,
                         doc="this coil's octupole coefficient c_3, m^2 (default: from field.model; 0 for the dipole)"),
}

SCHEMA: dict[str, Any] = {
    "name": Field(str, required=True, doc="scenario name"),
    "dim": Field(int, required=True, choices=(2, 3), doc="2 (vertical plane) or 3"),
    "k": Field(float, default=1.3e-7, min=1e-12, max=1e-3, doc="field constant, J m^3/A"),
    "coils": Field(list, required=True, doc="array of [[coils]] tables"),
    "ball": {
        "mass_kg": Field(float, default=8e-4, min=1e-6, max=1.0, doc="ball mass in kg (0.8 g = 0.0008)"),
        "density_kg_m3": Field(float, default=7500.0, min=500.0, max=25000.0, doc="ball density, kg/m^3"),
    },
    "payload": {
        "mass_kg": Field(float, default=0.0, min=0.0, max=1.0, doc="non-magnetic payload mass in kg (1 g = 0.001)"),
        "density_kg_m3": Field(float, default=7800.0, min=100.0, max=25000.0, doc="payload density, kg/m^3"),
    },
    "fluid": {
        "medium": Field(str, default="oil", choices=("oil", "air", "custom"), doc="preset or custom"),
        "density_kg_m3": Field(float, default=None, min=0.0, max=5000.0, doc="fluid density, kg/m^3"),
        "viscosity_pa_s": Field(float, default=None, min=0.0, max=10.0, doc="dynamic viscosity, Pa s"),
        "drag_coeff": Field(float, default=None, min=0.0, max=5.0, doc="quadratic drag coefficient C_d"),
        "drag_scale": Field(float, default=1.0, min=0.0, max=20.0, doc="multiplies both drag terms (default 1)"),
    },
    "field": {
        "model": Field(str, default="dipole", choices=("dipole", "finite"),
                       doc="coil field model: point dipole or finite solenoid (multipole series)"),
        "coil_inner_radius_m": Field(float, default=0.005, min=0.0, max=1.0,
                                     doc="winding inner radius, m (finite model)"),
        "coil_outer_radius_m": Field(float, default=0.015, min=1e-4, max=1.0,
                                     doc="winding outer radius, m (finite model)"),
        "coil_length_m": Field(float, default=0.04, min=1e-4, max=2.0, doc="winding length, m (finite model)"),
    },
    "driver": {
        "coil_r_ohm": Field(float, default=30.0, min=0.1, max=1e4, doc="coil resistance, ohm"),
        "coil_l_h": Field(float, default=0.05, min=1e-6, max=10.0, doc="coil inductance in H (50 mH = 0.05)"),
        "supply_v": Field(float, default=60.0, min=0.1, max=1000.0, doc="H-bridge supply, V"),
        "current_limit_a": Field(float, default=0.0, min=0.0, max=1000.0, doc="|I| cap, A; 0 = supply_v/coil_r_ohm"),
    },
    "workspace": {
        "center_m": Field(list, required=True, doc="workspace centre, m", check=_num_list(None, -2.0, 2.0)),
        "size_m": Field(list, required=True, doc="workspace full extent per axis, m", check=_num_list(None, 1e-3, 2.0)),
        "keepout_radius_m": Field(float, default=0.02, min=0.0, max=1.0, doc="no-go radius around each coil centre, m"),
        "walls": Field(bool, default=True, doc="the box walls stop the ball (inelastic)"),
    },
    "timing": {
        "control_period_s": Field(float, default=0.01, min=1e-4, max=0.2, doc="control period, s (10 ms = 0.01)"),
        "substep_s": Field(float, default=0.001, min=1e-6, max=0.001, doc="physics sub-step, s (<= 1 ms)"),
    },
    "camera": {
        "fps": Field(float, default=100.0, min=1.0, max=10000.0, doc="camera frame rate, 1/s"),
        "latency_frames": Field(int, default=1, min=0, max=20, doc="frames of latency"),
        "noise_m": Field(
            float, default=2e-4, min=0.0, max=0.01, doc="position noise std per axis, m (0.2 mm = 0.0002)"
        ),
        "velocity_smoothing": Field(float, default=0.0, min=0.0, max=0.99, doc="EMA factor of the velocity estimate"),
        "drop_prob": Field(float, default=0.0, min=0.0, max=0.9, doc="probability that a frame is lost (0.05 = 5 %)"),
        "outlier_prob": Field(float, default=0.0, min=0.0, max=0.5,
                              doc="probability that a detection is false, uniform over the workspace (0.01 = 1 %)"),
        "tracker": Field(bool, default=True,
                         doc="host and bench track the ball with the gated alpha-beta filter (false: raw detections)"),
        "tracker_accel_m_s2": Field(float, default=5.0, min=0.01, max=1000.0,
                                    doc="std of the acceleration the tracker does not know, m/s^2 (smoothing vs lag)"),
    },
    "episode": {
        "max_time_s": Field(float, default=10.0, min=0.01, max=3600.0, doc="episode length, s"),
        "target_mode": Field(str, default="random", choices=("random", "path"), doc="target schedule"),
        "target_dwell_s": Field(
            list, default=[1.5, 3.0], doc="[min, max] dwell between switches, s", check=_num_list(2, 0.01, 3600.0)
        ),
        "target_margin": Field(float, default=0.8, min=0.0, max=1.0, doc="inner fraction of the workspace for targets"),
        "start_margin": Field(float, default=0.6, min=0.0, max=1.0, doc="inner fraction of the workspace for starts"),
        "start_speed_m_s": Field(float, default=0.0, min=0.0, max=1.0, doc="std of the start velocity per axis, m/s"),
        "min_power_start_frac": Field(
            float, default=0.5, min=0.0, max=1.0,
            doc="fraction of resets at the minimum-power hold (the bench's start) rather than the smooth hold branch "
            "(only where coils outnumber axes, i.e. 3D)",
        ),
        "terminate_on_contact": Field(bool, default=True, doc="end the episode when the ball touches a wall"),
        "path_waypoints_m": Field(list, default=[], doc="closed path of targets for target_mode='path', m"),
        "path_leg_s": Field(float, default=3.0, min=0.01, max=3600.0, doc="time per path leg, s"),
    },
    "reward": {
        "alpha": Field(float, default=1.0, min=0.0, max=1e6, doc="reward scale"),
        "sigma_p": Field(float, default=0.15, min=1e-6, max=100.0, doc="position-error width (relative to extent)"),
        "sigma_v_mm_s": Field(float, default=50.0, min=1e-6, max=1e6, doc="speed width, mm/s"),
        "band_bonus": Field(
            float, default=0.0, min=0.0, max=1e6, doc="bonus per step while every axis error is within the band"
        ),
        "band_frac": Field(float, default=0.05, min=1e-6, max=1.0, doc="the bonus band, fraction of the extent"),
        "duty_rate_cost": Field(
            float, default=0.0, min=0.0, max=1e6,
            doc="cost per step of the squared change of the coils' duties (sum over coils): a smooth drive",
        ),
        "duty_rate_in_band": Field(
            bool, default=False, doc="charge duty_rate_cost only while every axis is within the band",
        ),
        "duty_rate_settle_s": Field(
            float, default=0.0, min=0.0, max=3600.0,
            doc="with duty_rate_in_band: charge it only once the ball has stayed in the band this long, s",
        ),
    },
    "remap": {
        "enabled": Field(bool, default=True, doc="multiply actions by min(d_m^2, 1)"),
        "reference_distance_m": Field(
            float, default=0.0, min=0.0, max=10.0, doc="normalizing distance, m; 0 = coil-to-workspace-centre distance"
        ),
    },
}


def _unit_rows(a: np.ndarray, key: str) -> np.ndarray:
    norms = np.linalg.norm(a, axis=1)
    if np.any(norms < 1e-9):
        raise ConfigError(f"'{key}': a coil axis has zero length")
    return a / norms[:, None]


def from_dict(data: dict[str, Any], where: str = "") -> Scenario:
    """Build and check a Scenario from a parsed config dict (a TOML file's contents)."""
    cfg = validate(data, SCHEMA, where=where)
    loc = f"{where}: " if where else ""
    dim = cfg["dim"]
    coils = cfg["coils"]
    if not coils or not all(isinstance(c, dict) for c in coils):
        raise ConfigError(f"{loc}'coils' must be a non-empty array of [[coils]] tables")
    coils = [validate(c, COIL_SCHEMA, where=where, prefix=f"coils[{i}].") for i, c in enumerate(coils)]
    for i, c in enumerate(coils):
        for key in ("center_m", "axis"):
            if len(c[key]) != dim:
                raise ConfigError(f"{loc}'coils[{i}].{key}' must have {dim} entries (dim = {dim}), got {len(c[key])}")
    ws = cfg["workspace"]
    for key in ("center_m", "size_m"):
        if len(ws[key]) != dim:
            raise ConfigError(f"{loc}'workspace.{key}' must have {dim} entries (dim = {dim}), got {len(ws[key])}")
    fl = cfg["fluid"]
    if fl["medium"] == "custom":
        missing = [k for k in ("density_kg_m3", "viscosity_pa_s", "drag_coeff") if fl[k] is None]
        if missing:
            raise ConfigError(f"{loc}fluid.medium = 'custom' needs 'fluid.{missing[0]}'")
        fluid = Fluid("custom", fl["density_kg_m3"], fl["viscosity_pa_s"], fl["drag_coeff"], fl["drag_scale"])
    else:
        base = FLUID_PRESETS[fl["medium"]]
        fluid = Fluid(fl["medium"], **{k: (fl[k] if fl[k] is not None else v) for k, v in base.items()},
                      drag_scale=fl["drag_scale"])
    fm = cfg["field"]
    if fm["coil_inner_radius_m"] >= fm["coil_outer_radius_m"]:
        raise ConfigError(f"{loc}'field.coil_inner_radius_m' = {fm['coil_inner_radius_m']} must be below "
                          f"'field.coil_outer_radius_m' = {fm['coil_outer_radius_m']}")
    drv = cfg["driver"]
    limit = drv["current_limit_a"] or drv["supply_v"] / drv["coil_r_ohm"]
    if limit > drv["supply_v"] / drv["coil_r_ohm"] * (1 + 1e-9):
        raise ConfigError(
            f"{loc}'driver.current_limit_a' = {limit} A exceeds supply_v/coil_r_ohm = "
            f"{drv['supply_v'] / drv['coil_r_ohm']:.3g} A, which the H-bridge cannot drive"
        )
    tm = cfg["timing"]
    ratio = tm["control_period_s"] / tm["substep_s"]
    if abs(ratio - round(ratio)) > 1e-6:
        raise ConfigError(
            f"{loc}'timing.substep_s' = {tm['substep_s']} must divide control_period_s = {tm['control_period_s']}"
        )
    ep = cfg["episode"]
    lo_s, hi_s = ep["target_dwell_s"]  # two numbers (checked by the schema)
    dwell = (float(lo_s), float(hi_s))
    if dwell[0] > dwell[1]:
        raise ConfigError(f"{loc}'episode.target_dwell_s' must be [min, max] with min <= max, got {list(dwell)}")
    waypoints = ep["path_waypoints_m"]
    for i, w in enumerate(waypoints):
        msg = _num_list(dim, -2.0, 2.0)(w) if isinstance(w, list) else "must be a list of numbers"
        if msg:
            raise ConfigError(f"{loc}'episode.path_waypoints_m[{i}]' {msg}")
    if ep["target_mode"] == "path" and len(waypoints) < 2:
        raise ConfigError(f"{loc}'episode.path_waypoints_m' needs at least 2 waypoints for target_mode = 'path'")
    scen = Scenario(
        name=cfg["name"],
        dim=dim,
        coil_centers_m=np.array([c["center_m"] for c in coils], dtype=float),
        coil_axes=_unit_rows(np.array([c["axis"] for c in coils], dtype=float), "coils.axis"),
        polarity=np.array([c["polarity"] for c in coils], dtype=float),
        k=cfg["k"],
        ball_mass_kg=cfg["ball"]["mass_kg"],
        ball_density_kg_m3=cfg["ball"]["density_kg_m3"],
        payload_mass_kg=cfg["payload"]["mass_kg"],
        payload_density_kg_m3=cfg["payload"]["density_kg_m3"],
        fluid=fluid,
        coil_r_ohm=drv["coil_r_ohm"],
        coil_l_h=drv["coil_l_h"],
        supply_v=drv["supply_v"],
        current_limit_a=float(limit),
        workspace_center_m=np.array(ws["center_m"], dtype=float),
        workspace_size_m=np.array(ws["size_m"], dtype=float),
        keepout_radius_m=ws["keepout_radius_m"],
        walls=ws["walls"],
        control_period_s=tm["control_period_s"],
        substep_s=tm["substep_s"],
        camera=CameraSettings(**cfg["camera"]),
        episode=EpisodeSettings(
            max_time_s=ep["max_time_s"],
            target_mode=ep["target_mode"],
            target_dwell_s=dwell,
            target_margin=ep["target_margin"],
            start_margin=ep["start_margin"],
            start_speed_m_s=ep["start_speed_m_s"],
            min_power_start_frac=ep["min_power_start_frac"],
            terminate_on_contact=ep["terminate_on_contact"],
            path_waypoints_m=tuple(tuple(float(x) for x in w) for w in waypoints),
            path_leg_s=ep["path_leg_s"],
        ),
        reward=RewardSettings(**cfg["reward"]),
        remap=RemapSettings(**cfg["remap"]),
        source=where,
        field_model=FieldSettings(**fm),
        coil_k_scale=np.array([c["k_scale"] for c in coils], dtype=float),
        coil_r_ohm_by_coil=np.array([np.nan if c["coil_r_ohm"] is None else c["coil_r_ohm"] for c in coils]),
        coil_l_h_by_coil=np.array([np.nan if c["coil_l_h"] is None else c["coil_l_h"] for c in coils]),
        coil_octupole_m2=np.array([np.nan if c["octupole_m2"] is None else c["octupole_m2"] for c in coils]),
    )
    check_geometry(scen, where=where)
    return scen


def check_geometry(scen: Scenario, where: str = "") -> None:
    """Reject impossible rigs: workspace (plus ball) reaching into a coil keep-out, a path
    outside the workspace, or a workspace centre no current within the limit can hold."""
    loc = f"{where}: " if where else ""
    if scen.net_weight_n <= 0:
        raise ConfigError(f"{loc}'ball.density_kg_m3' / 'fluid.density_kg_m3': the ball floats (buoyancy >= gravity)")
    lo, hi = scen.workspace_lo_m, scen.workspace_hi_m
    reach = scen.keepout_radius_m + scen.ball_radius_m
    for i, c in enumerate(scen.coil_centers_m):
        nearest = np.clip(c, lo, hi)
        gap = float(np.linalg.norm(nearest - c))
        if gap < reach:
            raise ConfigError(
                f"{loc}'workspace' reaches into the keep-out of coil {i} ('coils[{i}].center_m'): "
                f"{gap * 1e3:.1f} mm from its centre, need >= keepout_radius_m + ball radius = {reach * 1e3:.1f} mm"
            )
    if scen.field_model.model == "finite":
        # The series converges outside the sphere that holds the winding (coil_field).
        src_r = scen.field_model.shape.source_radius_m
        for i, c in enumerate(scen.coil_centers_m):
            gap = float(np.linalg.norm(np.clip(c, lo, hi) - c))
            if gap < src_r + scen.ball_radius_m:
                raise ConfigError(
                    f"{loc}'field.model' = 'finite': the workspace comes {gap * 1e3:.1f} mm from coil {i}, "
                    f"inside its winding's sphere ({src_r * 1e3:.1f} mm plus the ball radius), where the coil's "
                    "multipole series does not hold; "
                    "use a smaller coil ('field.coil_outer_radius_m', 'field.coil_length_m') or move the workspace"
                )
    for i, w in enumerate(scen.episode.path_waypoints_m):
        if np.any(np.asarray(w) < lo - 1e-12) or np.any(np.asarray(w) > hi + 1e-12):
            raise ConfigError(f"{loc}'episode.path_waypoints_m[{i}]' = {list(w)} lies outside the workspace")
    from pentabot.model.field import hold_currents  # local: field imports nothing from here at module level

    if scen.episode.path_waypoints_m:
        _, resid = hold_currents(np.asarray(scen.episode.path_waypoints_m), scen)
        bad = np.flatnonzero(resid > 1e-3)
        if bad.size:
            i = int(bad[0])
            raise ConfigError(
                f"{loc}'episode.path_waypoints_m[{i}]' = {list(scen.episode.path_waypoints_m[i])} is not reachable: "
                f"no currents within driver.current_limit_a = {scen.current_limit_a:g} A hold the ball there"
            )
    _, resid = hold_currents(scen.workspace_center_m[None, :], scen)
    if resid[0] > 1e-3:
        raise ConfigError(
            f"{loc}'workspace.center_m' = {np.round(scen.workspace_center_m, 4).tolist()} m is not reachable: no "
            f"currents within driver.current_limit_a = {scen.current_limit_a:g} A hold the ball there (relative force "
            f"residual {resid[0]:.2g}); move the workspace, the coils, or raise the current limit"
        )


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a built-in scenario by name ("2d", "3d", "transport") or a TOML file by path."""
    text = str(name_or_path)
    if text in BUILTIN_SCENARIOS:
        path = SCENARIO_DIR / f"{text}.toml"
    else:
        path = Path(text)
        if not path.exists():
            raise ConfigError(
                f"scenario {text!r} not found: use one of {', '.join(BUILTIN_SCENARIOS)} or a path to a .toml file"
            )
    data = load_file(path, "scenario file")
    if "base" in data:
        data = _with_base(data, path)
    return from_dict(data, where=str(path))


def _with_base(data: dict[str, Any], path: Path) -> dict[str, Any]:
    """A file with `base = "2d"` (a built-in name, or a file relative to this one) states only what
    differs: each of its tables updates the base's table key by key; [[coils]] replaces the base's."""
    base_ref = data["base"]
    if not isinstance(base_ref, str):
        raise ConfigError(f"{path}: 'base' must be a built-in scenario name or a file path, got {base_ref!r}")
    base_path = SCENARIO_DIR / f"{base_ref}.toml" if base_ref in BUILTIN_SCENARIOS else path.parent / base_ref
    if not base_path.exists():
        raise ConfigError(f"{path}: 'base' = {base_ref!r} not found: use one of {', '.join(BUILTIN_SCENARIOS)} "
                          "or a path relative to this file")
    base = load_file(base_path, "scenario file")
    if "base" in base:
        raise ConfigError(f"{path}: its base {base_path} has a base of its own; one level only")
    out = dict(base)
    for key, value in data.items():
        if key == "base":
            continue
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = {**out[key], **value}
        else:
            out[key] = value
    return out
