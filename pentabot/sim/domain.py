"""Domain randomization over the robustness bench's ranges: each env draws its own plant and
camera at every reset, uniformly within the ranges of a `domain:` table (training hyperparameters).

What varies (all uniform, independently per env; 0 turns a line off):
  k_range            all coils' field constant k x (1 +- k_range)
  k_coil_range       each coil's field gain x (1 +- k_coil_range) on top (scatter between coils)
  coil_r_range       coil resistance x (1 +- coil_r_range) (the same for every coil of a rig)
  coil_l_range       coil inductance x (1 +- coil_l_range)
  mass_range         ball (+ payload) mass x (1 +- mass_range)
  payload_max        an extra point mass in [0, payload_max] x the ball's mass (weight + inertia)
  drag_min/drag_max  drag x [drag_min, drag_max] (log-uniform; 1/1 = off)
  tilt_deg           each coil's axis tilted by up to tilt_deg, in a random direction
  coil_pos_mm        each coil's centre moved by up to coil_pos_mm per axis
  noise_max_mm       camera noise std uniform in [scenario's, noise_max_mm]
  latency_max_frames camera latency uniform in {0 .. latency_max_frames} frames
  drop_max           chance a camera frame is dropped, uniform in [0, drop_max]
  outlier_max        chance a detection is a false one (anywhere in the workspace box), uniform in [0, outlier_max]
  corner_frac        this fraction of the plant draws (k, gains, R, L, mass, payload, drag) sits at an end of its
                     range instead of inside it: the bench tests the ends
  camera_corner_frac this fraction of the camera draws puts the noise std and the latency at an end of their
                     ranges (the bench's noise 1 mm and latency 3 cells; uniform draws rarely reach them)
  floor_start_frac   this fraction of episodes starts with the ball at rest on the floor, coils off (lift-off)
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pentabot.errors import UsageError
from pentabot.model.scenario import Scenario

# key -> (default = off, lower bound, upper bound, what it is); the hyperparameter schema is built from this.
DOMAIN_KEYS: dict[str, tuple[float, float, float, str]] = {
    "k_range": (0.0, 0.0, 0.9, "field constant k of all coils x (1 +- k_range)"),
    "k_coil_range": (0.0, 0.0, 0.9, "per-coil field gain x (1 +- k_coil_range), on top of k_range"),
    "coil_r_range": (0.0, 0.0, 0.9, "coil resistance x (1 +- coil_r_range)"),
    "coil_l_range": (0.0, 0.0, 0.9, "coil inductance x (1 +- coil_l_range)"),
    "mass_range": (0.0, 0.0, 0.9, "ball (+ payload) mass x (1 +- mass_range)"),
    "payload_max": (0.0, 0.0, 5.0, "extra point mass in [0, payload_max] x the ball's mass"),
    "drag_min": (1.0, 0.05, 1.0, "drag x [drag_min, drag_max], log-uniform"),
    "drag_max": (1.0, 1.0, 20.0, "drag x [drag_min, drag_max], log-uniform"),
    "tilt_deg": (0.0, 0.0, 30.0, "coil axis tilt up to this angle, degrees"),
    "coil_pos_mm": (0.0, 0.0, 20.0, "coil centre offset up to this, mm per axis"),
    "noise_max_mm": (0.0, 0.0, 10.0, "camera noise std up to this, mm (0: the scenario's)"),
    "latency_max_frames": (0.0, 0.0, 10.0, "camera latency uniform in 0..this many frames (0: the scenario's)"),
    "drop_max": (0.0, 0.0, 0.5, "chance of a dropped camera frame, uniform in [0, drop_max]"),
    "outlier_max": (0.0, 0.0, 0.5, "chance of an outlier detection, uniform in [0, outlier_max]"),
    "corner_frac": (0.0, 0.0, 1.0, "fraction of plant draws at an end of their range (the bench's cells)"),
    "camera_corner_frac": (0.0, 0.0, 1.0, "fraction of camera draws with noise and latency at an end of their range"),
    "floor_start_frac": (0.0, 0.0, 1.0, "fraction of episodes starting at rest on the floor with the coils off"),
}


def domain_defaults() -> dict[str, float]:
    """Every domain key at its default (nothing randomized)."""
    return {k: v[0] for k, v in DOMAIN_KEYS.items()}


def domain_active(cfg: dict[str, float] | None) -> bool:
    """Whether a domain table randomizes anything (UsageError for a key it does not know)."""
    if not cfg:
        return False
    unknown = sorted(set(cfg) - set(DOMAIN_KEYS))
    if unknown:
        raise UsageError(f"domain: unknown key(s) {unknown}; use {sorted(DOMAIN_KEYS)}")
    base = domain_defaults()
    return any(float(cfg.get(k, base[k])) != base[k] for k in DOMAIN_KEYS)


def _perpendicular_unit(axis: np.ndarray, rng: np.random.Generator, n: int) -> np.ndarray:
    """n random unit vectors perpendicular to `axis` (D,): in 2D +-the in-plane normal."""
    if axis.size == 2:
        normal = np.array([-axis[1], axis[0]])
        return normal[None, :] * rng.choice((-1.0, 1.0), size=(n, 1))
    v = rng.standard_normal((n, 3))
    v -= (v @ axis)[:, None] * axis[None, :]
    return v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)


class DomainRandomizer:
    """Draws and applies per-env plants and cameras for a BatchSim (see the module docstring)."""

    def __init__(self, scenario: Scenario, cfg: dict[str, Any], rng: np.random.Generator):
        unknown = sorted(set(cfg) - set(DOMAIN_KEYS))
        if unknown:
            raise UsageError(f"domain: unknown key(s) {unknown}; use {sorted(DOMAIN_KEYS)}")
        self.cfg = {**domain_defaults(), **{k: float(v) for k, v in cfg.items()}}
        for key, (_, lo, hi, _doc) in DOMAIN_KEYS.items():
            if not lo <= self.cfg[key] <= hi:
                raise UsageError(f"domain.{key} = {self.cfg[key]} is outside [{lo}, {hi}]")
        if self.cfg["drag_min"] > self.cfg["drag_max"]:
            raise UsageError("domain.drag_min must be <= domain.drag_max")
        self.scenario = scenario
        self.rng = rng
        c = self.cfg
        self.max_latency_frames = int(round(c["latency_max_frames"]))
        self.varies_camera = bool(c["noise_max_mm"] or c["latency_max_frames"] or c["drop_max"] or c["outlier_max"])
        self.varies_geometry = bool(c["tilt_deg"] or c["coil_pos_mm"])
        self.varies_gain = bool(c["k_coil_range"])
        # 0..1: every range at this fraction of its width (a curriculum widens them during training)
        self.scale = 1.0

    def _unit(self, shape: int | tuple[int, ...]) -> np.ndarray:
        """Draws in [0, 1]: uniform, or (corner_frac of them) exactly 0 or 1."""
        u = self.rng.random(shape)
        corner = self.rng.random(shape) < self.cfg["corner_frac"]
        u[corner] = np.round(u[corner])
        return u

    def _at_ends(self, values: np.ndarray, lo: Any, hi: Any, frac: float) -> np.ndarray:
        """`values` with `frac` of them (independently) moved to `lo` or `hi`, each end equally likely."""
        ends = self.rng.random(len(values)) < frac
        top = self.rng.random(len(values)) < 0.5
        out = values.copy()
        out[ends] = np.where(top[ends], hi, lo)
        return out

    def _uniform(self, half: float, n: int | tuple[int, ...]) -> np.ndarray:
        return 1.0 + half * (2.0 * self._unit(n) - 1.0) if half else np.ones(n)

    def apply(self, idx: np.ndarray, physics: Any, camera: Any) -> np.ndarray:
        """Draw new plants and cameras for envs `idx` (applied to `physics` and `camera`);
        returns a bool mask over idx of the envs that start on the floor."""
        s, rng, n = self.scenario, self.rng, len(idx)
        n_all, n_coils, dim = physics.n_envs, s.n_coils, s.dim
        f = self.scale
        unscaled = ("drag_min", "drag_max", "noise_max_mm", "latency_max_frames")  # scaled below
        c = {k: (v if k in unscaled else v * f) for k, v in self.cfg.items()}

        def full(values: np.ndarray, shape_tail: tuple[int, ...] = ()) -> np.ndarray:
            out = np.ones((n_all, *shape_tail))
            out[idx] = values
            return out

        lo, hi = np.log(c["drag_min"]) * f, np.log(c["drag_max"]) * f
        drag = np.exp(lo + (hi - lo) * self._unit(n))
        kw: dict[str, Any] = {
            "mass_scale": full(self._uniform(c["mass_range"], n)),
            "drag_scale": full(drag),
            "r_scale": full(self._uniform(c["coil_r_range"], n)),
            "l_scale": full(self._uniform(c["coil_l_range"], n)),
            "k_scale": full(self._uniform(c["k_range"], n)),
            "payload_kg": np.zeros(n_all),
        }
        kw["payload_kg"][idx] = self._unit(n) * c["payload_max"] * s.ball_mass_kg
        if self.varies_gain:
            kw["coil_gain"] = full(self._uniform(c["k_coil_range"], (n, n_coils)), (n_coils,))
        if self.varies_geometry:
            centers = np.broadcast_to(s.coil_centers_m, (n, n_coils, dim)).copy()
            axes = np.broadcast_to(s.coil_axes, (n, n_coils, dim)).copy()
            centers += rng.uniform(-1.0, 1.0, (n, n_coils, dim)) * c["coil_pos_mm"] * 1e-3
            for i in range(n_coils):
                tilt = np.radians(rng.uniform(0.0, c["tilt_deg"], n))
                perp = _perpendicular_unit(axes[0, i], rng, n)
                axes[:, i] = np.cos(tilt)[:, None] * axes[:, i] + np.sin(tilt)[:, None] * perp
            full_c = np.broadcast_to(s.coil_centers_m, (n_all, n_coils, dim)).copy()
            full_a = np.broadcast_to(s.coil_axes, (n_all, n_coils, dim)).copy()
            full_c[idx], full_a[idx] = centers, axes
            kw["centers_m"], kw["axes"] = full_c, full_a
        physics.set_variation(idx, **kw)
        if self.varies_camera:
            noise_lo = float(s.camera.noise_m)
            noise_hi = noise_lo + f * max(0.0, c["noise_max_mm"] * 1e-3 - noise_lo)
            nominal = int(s.camera.latency_frames)
            lat_lo = lat_hi = nominal
            if self.max_latency_frames:  # 0 .. max around the scenario's latency, at the scale's fraction
                lat_a = int(round(nominal * (1.0 - f)))
                lat_b = int(round(nominal + f * (self.max_latency_frames - nominal)))
                lat_lo, lat_hi = min(lat_a, lat_b), max(lat_a, lat_b)
                latency = rng.integers(lat_lo, lat_hi + 1, n)
            else:
                latency = np.full(n, nominal)
            noise_m = rng.uniform(noise_lo, noise_hi, n)
            if c["camera_corner_frac"]:  # drawn only when asked, so recipes without it keep their streams
                noise_m = self._at_ends(noise_m, noise_lo, noise_hi, c["camera_corner_frac"])
                latency = self._at_ends(latency, lat_lo, lat_hi, c["camera_corner_frac"])
            camera.set_variation(
                idx,
                noise_m=noise_m,
                latency_frames=latency,
                drop_prob=rng.uniform(0.0, c["drop_max"], n),
                outlier_prob=rng.uniform(0.0, c["outlier_max"], n),
            )
        return rng.random(n) < c["floor_start_frac"]
