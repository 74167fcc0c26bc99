"""Excitation for system identification: a conservative controller holds the ball while a
small PRBS or chirp is added to the duties.

`ExcitingController` wraps any classical controller (the model-based baseline by default):

- a Smith predictor: an alpha-beta observer estimates the camera-delayed ball, which is moved
  on to "now" with the accelerations the duties of the periods since its frame should give (the
  PD law's, plus the excitation's through the nominal field); the inner controller gets that
  prediction and does not extrapolate itself. It predicts over `hold_latency_frames` (default:
  the nominal camera's plus one, the middle of the bench's 0-3 frames for a nominal 1). Why:
  the former hold (PD 150/16, extrapolating p + v * latency over the nominal latency) lost the
  ball on every synthetic rig with 3 frames of latency and, in 3D, held even a 0-frame rig only
  10-50 % of each second with the excitation on; this one, with the bench's 400/30, holds both
  (`pentabot bench ident`);
- an outer integrator shifts the target the inner controller sees, so the hold survives a rig
  whose field gain or weight differs from the nominal model by tens of percent (the force is
  homogeneous in the currents: a gain error is a steady force error, which the integrator
  removes);
- the excitation, per coil independent and within `amplitude` (duty), is added to the inner
  duties; the sum is kept within the polarity and duty limits;
- a safety gate: when the ball strays more than `safe_frac` of the workspace half-extent from
  the target, the excitation pauses until it is back within half of that;
- the feedback takes a fresh measurement only every `fresh_every` cycles (default 2: "fresh"
  rows) and runs on its own prediction in between. Why: a closed loop feeds the camera noise
  into the duties, and a fit that uses the same measurements both to estimate the ball's state
  and to explain the response to those duties is biased (and made the 3D fit stall): on a 3D
  rig with 0.9 mm of noise the gains came out +5..+11 % without decimation, -2.5..+0.6 % with
  it. With fresh rows every duty depends only on fresh measurements, which identification
  leaves out of its residuals (fit.decimated_fresh), so the rest are independent of the duties
  that explain them. A decimated hold that keeps losing the ball (paused more than STRAY_LIMIT
  of the time: on the synthetic rigs, 3 frames of latency) falls back to every row for the rest
  of the run; the fit then uses all of those rows.

`log_values()` gives the per-cycle excitation for the telemetry log (columns `excite_i`) and
whether the cycle's measurement was fresh (`excite_fresh`).
"""

from __future__ import annotations

import collections
from dataclasses import dataclass

import numpy as np

from pentabot.errors import UsageError
from pentabot.model.controller import ControlInput

KINDS = ("prbs", "chirp")
# The automatic excitation amplitude (ExcitationSpec.resolved): this fraction of the hold duty,
# at most this much duty. On the synthetic rigs (`pentabot bench ident`) 0.1 duty in 2D (27 % of
# the hold) left the gains 3-5 % off on noisy rigs, 0.2 (53 %) brought them within ~1 %.
AUTO_AMPLITUDE_FRAC, AUTO_AMPLITUDE_MAX = 0.55, 0.2

# The hold's gains: the bench's tuned 400 / 30 with a derivative filter. A softer 150 / 16 was
# tried first: with field gains 15-25 % off, the model's uncompensated stiffness (that share of
# the 3D rig's 440 1/s^2) is close to such a kp, and the ball was lost (checked on seeded
# synthetic rigs: tests/test_ident.py, `pentabot bench ident`).
HOLD_KP_1_S2, HOLD_KD_1_S, HOLD_VEL_FILTER = 400.0, 30.0, 0.5
HOLD_EXTRA_LATENCY_FRAMES = 1    # the hold predicts over the nominal camera latency plus this
# A decimated hold (fresh_every > 1) that pauses the excitation more than STRAY_LIMIT of the time
# (an average over ~1 / STRAY_RATE cycles), after its first STRAY_AFTER_S, takes every row from
# then on: on the synthetic rigs the decimated hold lost the ball with 3 frames of latency
STRAY_RATE, STRAY_LIMIT, STRAY_AFTER_S = 0.005, 0.25, 2.0
OBS_ALPHA, OBS_BETA = 0.7, 0.4   # the fresh-row observer's position and velocity corrections


def hold_controller(scenario, kind: str = "model"):
    """The conservative stabilizing controller of an excitation run: the model-based (or PID)
    baseline of the nominal scenario with the hold's softer gains."""
    import dataclasses

    from pentabot.model.controllers.gains import load_gains

    g = load_gains(kind, scenario)
    dim = scenario.dim
    # no extrapolation over the latency here: ExcitingController hands it the predicted ball
    g = dataclasses.replace(g, kp_1_s2=np.full(dim, HOLD_KP_1_S2), kd_1_s=np.full(dim, HOLD_KD_1_S),
                            values={**g.values, "vel_filter": HOLD_VEL_FILTER, "predict_latency": False})
    if kind == "model":
        from pentabot.model.controllers.model_based import ModelBasedController

        return ModelBasedController(scenario, gains=g)
    if kind == "pid":
        from pentabot.model.controllers.pid import PidController

        return PidController(scenario, gains=g)
    raise UsageError(f"the excitation's hold controller must be 'model' or 'pid', got {kind!r}")


@dataclass(frozen=True)
class ExcitationSpec:
    """What is added to the duties: a PRBS (random +-amplitude held for 1..max_hold periods,
    independent per coil) or a chirp (a sine sweeping f_lo..f_hi, each coil phase-shifted)."""

    kind: str = "prbs"
    amplitude: float | None = None  # duty; None: AUTO_AMPLITUDE_FRAC of the hold duty, at most AUTO_AMPLITUDE_MAX
    max_hold: int = 3            # PRBS: longest hold of one level, periods
    f_lo_hz: float = 0.5         # chirp start
    f_hi_hz: float = 20.0        # chirp end
    sweep_s: float = 10.0        # chirp: one sweep, then it repeats
    seed: int = 0
    safe_frac: float = 0.5       # pause when |error| > safe_frac * half extent
    ki_1_s3: float = 300.0       # outer integrator (acceleration per m s)
    fresh_every: int = 2         # feedback from a fresh measurement every this many cycles
    hold_latency_frames: int | None = None  # the latency the hold predicts over (None: the scenario's camera's)

    def check(self) -> ExcitationSpec:
        """Raise a UsageError naming the bad setting."""
        if self.kind not in KINDS:
            raise UsageError(f"--excite-kind must be one of {', '.join(KINDS)}, got {self.kind!r}")
        if self.amplitude is not None and not 0.0 < self.amplitude <= 0.3:
            raise UsageError(f"--excite-amplitude must be within (0, 0.3] duty, got {self.amplitude}")
        if self.max_hold < 1:
            raise UsageError(f"excitation max_hold must be >= 1 period, got {self.max_hold}")
        if not 1 <= self.fresh_every <= 10:
            raise UsageError(f"excitation fresh_every must be within [1, 10] cycles, got {self.fresh_every}")
        if self.hold_latency_frames is not None and not 0 <= self.hold_latency_frames <= 10:
            raise UsageError(f"the hold's latency must be within [0, 10] frames, got {self.hold_latency_frames}")
        if not 0 < self.f_lo_hz < self.f_hi_hz:
            raise UsageError(f"chirp needs 0 < f_lo_hz < f_hi_hz, got {self.f_lo_hz}, {self.f_hi_hz}")
        return self

    def resolved(self, scenario) -> ExcitationSpec:
        """This spec with an automatic amplitude made concrete for `scenario`: a fraction of
        the largest duty that holds the ball at the workspace centre (2D 0.375 -> 0.2; 3D, where
        the centre coil alone holds with 0.14, 0.077). Why relative: 0.2 duty on the 3D rig's five
        coils, beside a 0.14 hold, lost the ball on half the synthetic rigs."""
        if self.amplitude is not None:
            return self
        import dataclasses

        from pentabot.model.field import hold_currents

        cur, _ = hold_currents(np.asarray(scenario.workspace_center_m, float)[None, :], scenario)
        hold = float(np.max(np.abs(cur[0]) / scenario.amp_per_duty_each))
        amp = min(AUTO_AMPLITUDE_MAX, AUTO_AMPLITUDE_FRAC * hold)
        return dataclasses.replace(self, amplitude=round(amp, 4))

    def as_dict(self) -> dict:
        """For the log header."""
        return dict(self.__dict__)


class ExcitationSignal:
    """The excitation sequence of `spec` for `n_coils` coils, one sample per control period."""

    def __init__(self, spec: ExcitationSpec, n_coils: int, period_s: float) -> None:
        self.spec, self.n_coils, self.period_s = spec.check(), int(n_coils), float(period_s)
        self.reset()

    def reset(self) -> None:
        self._rng = np.random.default_rng(self.spec.seed)
        self._level = self._rng.choice([-1.0, 1.0], self.n_coils)
        self._left = self._rng.integers(1, self.spec.max_hold + 1, self.n_coils)
        self._k = 0

    def next(self) -> np.ndarray:
        """The next period's excitation (C,), duty."""
        s = self.spec
        if s.kind == "prbs":
            out = self._level * s.amplitude
            self._left -= 1
            flip = self._left <= 0
            if flip.any():
                self._level[flip] *= -1.0
                self._left[flip] = self._rng.integers(1, s.max_hold + 1, int(flip.sum()))
        else:
            t = (self._k * self.period_s) % s.sweep_s
            rate = (s.f_hi_hz - s.f_lo_hz) / s.sweep_s
            phase = 2 * np.pi * (s.f_lo_hz * t + 0.5 * rate * t * t)
            # coils in quadrature/spread phases so their effects can be told apart
            out = s.amplitude * np.sin(phase + np.arange(self.n_coils) * np.pi / max(self.n_coils, 2))
        self._k += 1
        return out


class ExcitingController:
    """A holding controller plus excitation; implements pentabot.model.controller.Controller."""

    def __init__(self, inner, scenario, spec: ExcitationSpec | None) -> None:
        # spec None: the hold with its outer integrator only (a plain run on an unknown rig)
        self.inner, self.scenario = inner, scenario
        self.excites = spec is not None
        self.spec = (spec if spec is not None else ExcitationSpec()).check().resolved(scenario)
        # the latency the hold predicts over: stated, or the nominal camera's
        lat = self.spec.hold_latency_frames
        nominal_lat = scenario.camera.latency_frames + HOLD_EXTRA_LATENCY_FRAMES
        self.hold_latency_frames = int(nominal_lat if lat is None else lat)
        kind = self.spec.kind if self.excites else "hold"
        self.name = f"{getattr(inner, 'name', 'controller')}+{kind}"
        self.signal = ExcitationSignal(self.spec, scenario.n_coils, scenario.control_period_s)
        self.half_m = np.asarray(scenario.workspace_size_m, float) / 2
        gains = getattr(inner, "gains", None)
        self._kp = np.broadcast_to(np.asarray(getattr(gains, "kp_1_s2", 400.0), float), self.half_m.shape).astype(float)
        self._kd = np.broadcast_to(np.asarray(getattr(gains, "kd_1_s", 30.0), float), self.half_m.shape).astype(float)
        self._acc_cap = float(gains["accel_limit_m_s2"]) if gains is not None else 20.0
        self.reset()

    def reset(self) -> None:
        self.inner.reset()
        self.signal.reset()
        self._integral = np.zeros(self.scenario.dim)
        self._paused = False
        self._k = 0
        self._pos = self._vel = None
        # the camera shows the ball latency frames late: that image moved with the acceleration
        # asked for that many cycles ago
        lat = self.hold_latency_frames
        self._acc_hist = collections.deque([np.zeros(self.scenario.dim)] * (lat + 1), maxlen=lat + 1)
        self.fresh = True
        self._every = self.spec.fresh_every
        self._stray = 0.0
        self.last_excitation = np.zeros(self.scenario.n_coils)

    def act(self, inp: ControlInput) -> np.ndarray:
        s, scn = self.spec, self.scenario
        period = scn.control_period_s
        every = self._every
        self.fresh = self._k % every == 0 or self._pos is None
        self._k += 1
        meas = np.asarray(inp.pos_m, float)
        target = np.asarray(inp.target_m, float)
        if self._pos is None:
            pos, vel = meas.copy(), np.asarray(inp.vel_m_s, float).copy()
        else:  # the camera-delayed ball moved with the acceleration of the period before its frame
            acc = self._acc_hist[0]
            pos = self._pos + self._vel * period + 0.5 * acc * period**2
            vel = self._vel + acc * period
            if self.fresh:  # an alpha-beta correction from fresh measurements only (not the camera's velocity)
                innov = meas - pos
                pos = pos + OBS_ALPHA * innov
                vel = vel + OBS_BETA * innov / (period * every)
        self._pos, self._vel = pos, vel
        # a Smith predictor: the ball now is the delayed estimate moved on by the accelerations of
        # the periods since its frame (the inner controller does not extrapolate: hold_controller)
        now_pos, now_vel = pos.copy(), vel.copy()
        for acc in list(self._acc_hist)[1:]:
            now_pos += now_vel * period + 0.5 * acc * period**2
            now_vel += acc * period
        if self.fresh:
            rel = float(np.max(np.abs(target - meas) / self.half_m))
            # anti-windup by a cap: the shift is at most what 60 % of g needs (a ball stuck at a
            # wall far from the target must still be pulled back by it)
            self._integral += (target - pos) * period * every
            cap = 0.6 * 9.81 / (s.ki_1_s3 + 1e-12)
            np.clip(self._integral, -cap, cap, out=self._integral)
            if self._paused and rel < 0.5 * s.safe_frac:
                self._paused = False
            elif rel > s.safe_frac:
                self._paused = True
            # a decimated hold that keeps losing the ball (long latency) falls back to every row
            self._stray += (STRAY_RATE * every) * (float(self._paused) - self._stray)
            if every > 1 and self._k * period > STRAY_AFTER_S and self._stray > STRAY_LIMIT:
                self._every = 1
        shifted = target + s.ki_1_s3 * self._integral / self._kp
        duty = np.asarray(self.inner.act(ControlInput(now_pos, now_vel, shifted, inp.t_s, inp.obs)), float)
        exc = self.signal.next()
        if self._paused or not self.excites:
            exc = np.zeros_like(exc)
        out = duty + exc
        # keep each coil on its preferred sign and within the driver's duty cap
        pol = np.asarray(scn.polarity, float)
        lo = np.where(pol > 0, 0.0, -scn.max_duty)
        hi = np.where(pol > 0, scn.max_duty, 0.0)
        out = np.clip(out, lo, hi)
        self.last_excitation = out - duty
        self._acc_hist.append(self._expected_accel(now_pos, now_vel, target, duty, out))
        return out

    def _expected_accel(self, pos: np.ndarray, vel: np.ndarray, target: np.ndarray, duty: np.ndarray,
                        out: np.ndarray) -> np.ndarray:
        """The acceleration this period's duties should give, for the prediction: the PD law's
        (without the integral shift, which in steady state only cancels the model's error and
        moves the ball not at all) plus the excitation's through the nominal field."""
        from pentabot.model.field import magnetic_force

        scn = self.scenario
        acc = np.clip(self._kp * (target - pos) - self._kd * vel, -self._acc_cap, self._acc_cap)
        if np.any(out != duty):
            amp = scn.amp_per_duty_each
            f = magnetic_force(np.stack([pos, pos]), np.stack([out * amp, duty * amp]), scn)
            acc = acc + (f[0] - f[1]) / scn.effective_mass_kg
        return acc

    def log_values(self) -> dict[str, float]:
        """This cycle's excitation per coil, for the telemetry log."""
        out = {f"excite_{i}": float(v) for i, v in enumerate(self.last_excitation)}
        out["excite_fresh"] = int(self.fresh)
        return out

    def log_columns(self) -> list[str]:
        """The columns `log_values` fills."""
        return [f"excite_{i}" for i in range(self.scenario.n_coils)] + ["excite_fresh"]
