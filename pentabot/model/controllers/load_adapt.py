"""Adaptive load gain: one multiplicative scale on every coil's duty, adapted by the vertical error.

The dipole force is homogeneous of degree one in the currents (allocation.py) and the coils are
linear R-L circuits, so scaling every duty by s scales the magnetic force by s. A rig whose field
gain k is 20 % low, a ball 20 % heavier, or a ball carrying a payload twice its weight all need,
to first order, the same thing: the force the controller was built to ask for times a factor
s = (needed lift) / (lift the controller's model gives). The adapter integrates the error along
the up axis (gravity is along -(last axis)),

    s <- clip(s + rate * clip(e_up - vel_weight * v_up, +-err_clip) * dt, scale_min, scale_max),

so a ball that sags below its target (or falls: the velocity term reacts before the position
does) raises s until the weight is carried, and a ball riding above its target lowers it. It
is the one mechanism that lets a controller built for the nominal rig carry an unseen load: the
additive integrators of the PID laws and the policy's observation integral are sized for ~40 %
of the weight, a 1 g payload on the 0.8 g ball needs ~+100 %.

`handover(current_model_a, current_now_a)`: a controller that takes over a ball already held
(bumpless transfer) starts at the scale that maps the currents its model would use there onto
the currents the coils carry now (least squares); with the coils off it starts at 1. A cold
start (s = 1, the controller told nothing) with the 1 g payload drops the ball before an
adapter slow enough for noisy, late cameras catches it: it falls below the lowest height the
loaded ball can be held at within 2 A in ~0.1 s (`pentabot area --scenario transport`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LoadAdaptSettings:
    """The adapter's constants (gains.toml for the baselines, ONNX metadata for a policy)."""

    rate_1_m_s: float = 0.0  # ds/dt per metre of vertical error; 0 turns the adapter off
    vel_weight_s: float = 0.0  # s: the up velocity's weight in the adapted error (anticipates a fall)
    err_clip_m: float = 0.01  # per-step clip of the adapted error: a transit between targets barely moves s
    scale_min: float = 0.5
    scale_max: float = 3.0

    @property
    def enabled(self) -> bool:
        return self.rate_1_m_s > 0

    def to_text(self) -> str:
        """One metadata string, e.g. 'rate 50 vel 0 clip 0.01 min 0.5 max 3'."""
        return (f"rate {self.rate_1_m_s:g} vel {self.vel_weight_s:g} clip {self.err_clip_m:g} "
                f"min {self.scale_min:g} max {self.scale_max:g}")

    @staticmethod
    def from_text(text: str) -> LoadAdaptSettings:
        """The inverse of to_text; ValueError on a malformed string."""
        parts = text.split()
        keys = {"rate": "rate_1_m_s", "vel": "vel_weight_s", "clip": "err_clip_m", "min": "scale_min",
                "max": "scale_max"}
        if len(parts) % 2 or any(k not in keys for k in parts[::2]):
            raise ValueError(f"load adaptation {text!r}: expected 'rate R vel V clip C min A max B'")
        values = {keys[k]: float(v) for k, v in zip(parts[::2], parts[1::2], strict=True)}
        out = LoadAdaptSettings(**values)
        if not (0 < out.scale_min <= 1 <= out.scale_max and out.rate_1_m_s >= 0 and out.err_clip_m > 0):
            raise ValueError(f"load adaptation {text!r}: need rate >= 0, clip > 0 and min <= 1 <= max")
        return out


class LoadAdapter:
    """The adapted scale s of one run; `update` once per control period, then `apply` to the duty."""

    def __init__(self, settings: LoadAdaptSettings, period_s: float) -> None:
        self.settings, self.period_s = settings, float(period_s)
        self.reset()

    def reset(self, scale: float = 1.0) -> None:
        s = self.settings
        self.scale = float(np.clip(scale, s.scale_min, s.scale_max))

    def handover(self, current_model_a: np.ndarray, current_now_a: np.ndarray) -> float:
        """Start at the scale that maps the model's currents onto the ones holding the ball now
        (an adapter that is off stays at 1: it changes nothing)."""
        if not self.settings.enabled:
            self.reset()
            return self.scale
        model, now = np.asarray(current_model_a, float), np.asarray(current_now_a, float)
        denom = float(model @ model)
        self.reset(float(model @ now) / denom if denom > 1e-12 and np.abs(now).max() > 1e-9 else 1.0)
        return self.scale

    def handover_at(self, pos_m: np.ndarray, current_a: np.ndarray, scenario) -> float:
        """Start a policy's gain on a ball held at `pos_m` by `current_a`, the policy built on
        `scenario`: the scenario's force of those currents against the force that holds the bare
        ball there (allocation.handover_scale, by force: a redundant 3D rig holds the ball with
        another pattern of currents than the policy's rig would, e.g. with its coils tilted, and a
        ratio of the currents then started the gain at its floor). The bare ball: a scenario that
        names a payload (transport) must not make the reference heavier too, since the policy's
        duties are what it learned for the ball alone; the currents holding it reveal the load."""
        from pentabot.model.controllers.allocation import handover_scale

        if not self.settings.enabled:
            self.reset()
            return self.scale
        rig = scenario
        if rig.payload_mass_kg > 0:
            rig = rig.with_overrides(check=False, payload_mass_kg=0.0)
        return handover_scale(self, pos_m, current_a, rig)

    def handover_force(self, model_force_n: np.ndarray, needed_force_n: np.ndarray) -> float:
        """Start at the ratio of the model's force of the coils' present currents (`model_force_n`,
        D) to the force they really give, the one that holds the ball (`needed_force_n`: gravity
        and buoyancy cancelled): a model that thinks they give 25 % more than holds the ball is
        25 % too strong, so its duties must be scaled by 1.25. Currents that hold the ball say how
        strong the rig is, whatever pattern they are in (a redundant 3D rig holds it with many).
        Off: stays at 1."""
        if not self.settings.enabled:
            self.reset()
            return self.scale
        model, need = np.asarray(model_force_n, float), np.asarray(needed_force_n, float)
        denom = float(need @ need)
        self.reset(float(model @ need) / denom if denom > 1e-30 and float(model @ need) > 0 else 1.0)
        return self.scale

    def update(self, target_m: np.ndarray, pos_m: np.ndarray, vel_m_s: np.ndarray) -> float:
        """One period: the new scale from the error along the up (last) axis."""
        s = self.settings
        if not s.enabled:
            return self.scale
        err = float(target_m[-1] - pos_m[-1]) - s.vel_weight_s * float(vel_m_s[-1])
        err = min(max(err, -s.err_clip_m), s.err_clip_m)
        self.scale = min(max(self.scale + s.rate_1_m_s * err * self.period_s, s.scale_min), s.scale_max)
        return self.scale

    def apply(self, duty: np.ndarray) -> np.ndarray:
        """The duty scaled by s, clipped to [-1, 1]."""
        return np.clip(np.asarray(duty, float) * self.scale, -1.0, 1.0)


class BatchLoadAdapter:
    """LoadAdapter for N envs at once (the training envs: the policy learns with the gain it runs
    with in the loop). The same update and the same clip, as arrays: s (N,)."""

    def __init__(self, settings: LoadAdaptSettings, period_s: float, n: int) -> None:
        self.settings, self.period_s = settings, float(period_s)
        self.scale = np.ones(int(n))

    def reset(self, idx: np.ndarray, scale: np.ndarray | float = 1.0) -> None:
        """Start envs `idx` at `scale` (clipped to the settings' range), as LoadAdapter.reset."""
        s = self.settings
        self.scale[idx] = np.clip(scale, s.scale_min, s.scale_max)

    def handover(self, idx: np.ndarray, current_model_a: np.ndarray, current_now_a: np.ndarray) -> None:
        """LoadAdapter.handover for envs `idx`: each starts at the least-squares ratio of the currents
        holding its ball now (n, C) to the model's (n, C); coils off (a lift-off): 1."""
        model, now = np.asarray(current_model_a, float), np.asarray(current_now_a, float)
        denom = np.einsum("nc,nc->n", model, model)
        held = (denom > 1e-12) & (np.abs(now).max(axis=1) > 1e-9)
        ratio = np.einsum("nc,nc->n", model, now) / np.where(held, denom, 1.0)
        self.reset(idx, np.where(held, ratio, 1.0))

    def update(self, target_m: np.ndarray, pos_m: np.ndarray, vel_m_s: np.ndarray) -> np.ndarray:
        """One period for every env from (N, D) targets, estimated positions and velocities; the new scales."""
        s = self.settings
        if not s.enabled:
            return self.scale
        err = (target_m[:, -1] - pos_m[:, -1]) - s.vel_weight_s * vel_m_s[:, -1]
        err = np.clip(err, -s.err_clip_m, s.err_clip_m)
        np.clip(self.scale + s.rate_1_m_s * err * self.period_s, s.scale_min, s.scale_max, out=self.scale)
        return self.scale

    def apply(self, duty: np.ndarray) -> np.ndarray:
        """Duties (N, C) scaled per env, clipped to [-1, 1]."""
        return np.clip(duty * self.scale[:, None], -1.0, 1.0)
