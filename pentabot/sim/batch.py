"""The engine under both the gymnasium env and the SB3 VecEnv: N rigs of one scenario with
physics, camera model, targets, observation builder, reward and termination, stepped in one
numpy call. The gym env is this with N = 1, so both share one code path.

One control step: check the action (finite, right shape) -> clip to [-1, 1] -> remap with the
*measured* position (as the host does) -> physics for one control period -> camera frame
and the host's estimate (the gated tracker, or with camera.tracker = false the raw detection and
finite-difference velocity) -> targets -> reward (true state) -> termination -> observation.
Resets: the ball starts at rest (or with episode.start_speed_m_s) uniformly in the inner
episode.start_margin of the workspace, with the coils already carrying that point's hold
current (interpolated from a table; residual force < 1 % of the weight) and the previous
action set to the action that commands it, so an episode starts near a (unstable) equilibrium
and is learnable. Where coils outnumber axes (3D) the table is one smooth branch of the many holds
(outer coils), while the bench starts from the minimum-power hold (central coil alone at the centre):
a fraction episode.min_power_start_frac of resets starts at a minimum-power hold instead
(pentabot.model.field.MinPowerStartPool), so a policy meets both starts in training.
"""

from __future__ import annotations

from time import perf_counter

from typing import Any

import numpy as np
from numpy.typing import DTypeLike

from pentabot.errors import UsageError
from pentabot.model.controller import handover_current_a
from pentabot.model.controllers.load_adapt import BatchLoadAdapter, LoadAdaptSettings
from pentabot.model.estimator import make_tracker
from pentabot.model.field import hold_current_table, min_power_start_pool
from pentabot.model.observation import ObservationBuilder
from pentabot.sim.domain import DomainRandomizer, domain_active
from pentabot.sim.physics import BallPhysics
from pentabot.model.remap import remap_weight
from pentabot.sim.reward import band_mask, duty_rate_penalty, reward as reward_fn
from pentabot.model.scenario import Scenario
from pentabot.sim.sensor import CameraModel
from pentabot.model.targets import TargetSchedule


def _lap(prof: dict[str, float], stage: str, t0: float) -> float:
    now = perf_counter()
    prof[stage] = prof.get(stage, 0.0) + now - t0
    return now


LIFTED_M = 0.003  # a lift-off episode counts as lifted (contacts end it again) 3 mm above the floor


class InvalidActionError(UsageError, ValueError):
    """An action with NaN/inf or the wrong shape: refused before it reaches the state."""


class BatchSim:
    """N envs of one scenario. `reset()` / `reset_envs(idx)` / `step(action)`; arrays are (N, ...)."""

    def __init__(self, scenario: Scenario, n_envs: int, seed: int | None = None, remap: bool | None = None,
                 sigma_p: float | None = None, sigma_v_mm_s: float | None = None, dtype: DTypeLike = np.float64,
                 randomize: dict[str, float] | None = None, domain: dict[str, float] | None = None,
                 obs_version: int = 1, load_adapt: LoadAdaptSettings | None = None):
        self.scenario = s = scenario
        self.n_envs = n = int(n_envs)
        self.dtype: np.dtype[Any] = np.dtype(dtype)
        self.remap = s.remap.enabled if remap is None else bool(remap)
        self.sigma_p = s.reward.sigma_p if sigma_p is None else float(sigma_p)
        self.sigma_v_mm_s = s.reward.sigma_v_mm_s if sigma_v_mm_s is None else float(sigma_v_mm_s)
        self.randomize = dict(randomize or {})
        self.domain_cfg: dict[str, Any] | None = dict(domain) if domain is not None and domain_active(domain) else None
        self.hold_table = hold_current_table(s)
        frac = s.episode.min_power_start_frac if s.n_coils > s.dim else 0.0
        self.min_power_frac = float(frac)
        self.min_power_pool = min_power_start_pool(s) if frac > 0 else None
        self.builder = ObservationBuilder(s, version=obs_version)
        # The adaptive load gain the exported policy will run with (OnnxPolicy), in the loop while it
        # learns: duty * s per env, s started at the handover ratio of the holding duties (as the host's).
        self.load_adapt = (BatchLoadAdapter(load_adapt, s.control_period_s, n)
                           if load_adapt is not None and load_adapt.enabled else None)
        self.obs_dim = self.builder.obs_dim
        self.seed(seed)
        self.prev_action = np.zeros((n, s.n_coils), dtype=np.float32)
        # The duties requested last period (reward duty_rate_cost): at reset, the ones holding the ball.
        self.prev_duty = np.zeros((n, s.n_coils))
        self.band_steps = np.zeros(n, dtype=np.int64)   # periods in the band in a row (duty_rate_in_band)
        # Lift-off episodes (domain floor_start_frac): touching the floor does not end them until the ball has left it.
        self.lifting = np.zeros(n, dtype=bool)
        self.target_m = self.targets.target_m
        self.profile: dict[str, float] | None = None  # set to {} to accumulate seconds per stage (bench)

    def seed(self, seed: int | None) -> None:
        """Re-create all random streams from `seed` (physics, camera, targets, starts)."""
        s, n = self.scenario, self.n_envs
        root = np.random.SeedSequence(seed)
        phys_ss, cam_ss, tgt_ss, start_ss, dom_ss = root.spawn(5)  # the first four as before the domain stream
        self.physics = BallPhysics(s, n, seed=phys_ss, dtype=self.dtype)
        self.domain = (DomainRandomizer(s, self.domain_cfg, np.random.default_rng(dom_ss))
                       if self.domain_cfg is not None else None)
        max_latency = self.domain.max_latency_frames if self.domain is not None else 0
        # The policy observes what the host will hand it: the scenario's estimator (make_tracker; a
        # policy has no model, so the tracker gets no acceleration input, as on the host).
        self.camera = CameraModel(
            s, n, rng=np.random.default_rng(cam_ss), dtype=self.dtype, max_latency_frames=max_latency,
            tracker=make_tracker(s, n),
        )
        self.targets = TargetSchedule(s, n, np.random.default_rng(tgt_ss), dtype=self.dtype)
        self.rng = np.random.default_rng(start_ss)
        self.target_m = self.targets.target_m

    def set_reward_sigmas(self, sigma_p: float, sigma_v_mm_s: float) -> None:
        """Curriculum: the reward widths (sigma_p relative to the extent, sigma_v in mm/s)."""
        if not (sigma_p > 0 and sigma_v_mm_s > 0):
            raise UsageError(f"reward sigmas must be > 0, got sigma_p={sigma_p}, sigma_v={sigma_v_mm_s}")
        self.sigma_p, self.sigma_v_mm_s = float(sigma_p), float(sigma_v_mm_s)

    # ---- resets ----
    def reset(self) -> np.ndarray:
        """Reset every env; returns observations (N, obs_dim) float32."""
        self.builder.reset(self.n_envs)
        return self.reset_envs(np.arange(self.n_envs))

    def reset_envs(self, idx: np.ndarray) -> np.ndarray:
        """Reset envs `idx` (random start, hold currents, new targets); returns their observations."""
        s, n = self.scenario, len(idx)
        phys = self.physics
        if self.randomize:
            phys.randomize(self.randomize, idx)
        floor = self.domain.apply(idx, phys, self.camera) if self.domain is not None else None
        half = s.workspace_half_m * s.episode.start_margin
        pos = s.workspace_center_m + self.rng.uniform(-1.0, 1.0, size=(n, s.dim)) * half
        vel = self.rng.standard_normal((n, s.dim)) * s.episode.start_speed_m_s
        cur = self.hold_table.lookup(pos)
        pool = self.min_power_pool
        if pool is not None and len(pool.pos_m):
            mp = self.rng.random(n) < self.min_power_frac
            j = self.rng.integers(len(pool.pos_m), size=int(mp.sum()))
            pos[mp], cur[mp] = pool.pos_m[j], pool.current_a[j]
        nominal_a = cur.copy()   # the nominal rig's hold there: the load gain's handover reference
        if self.randomize or self.domain is not None:
            cur *= phys.hold_scale(idx)[:, None]
        cur = np.clip(cur, -s.current_limit_a, s.current_limit_a)
        if floor is not None and floor.any():
            # Lift-off episodes: the ball rests on the floor (the lowest face of the box), coils off.
            pos[floor, -1] = s.workspace_lo_m[-1]
            vel[floor] = 0.0
            cur[floor] = 0.0
        if self.domain is not None:
            self.lifting[idx] = False if floor is None else floor
        phys.reset(idx, pos_m=pos, vel_m_s=vel, current_a=cur)
        duty = cur / phys.amp_per_duty_env(idx)
        if self.load_adapt is not None:   # bumpless, as the host's handover: from the holding duties
            self.load_adapt.handover(idx, nominal_a, handover_current_a(duty, s))
        self.prev_duty[idx] = duty
        self.band_steps[idx] = 0
        w = remap_weight(pos, s) if self.remap else 1.0
        self.prev_action[idx] = np.clip(duty / w, -1.0, 1.0)
        self.camera.reset(idx, pos, 0.0, vel)
        self.targets.reset(idx, 0.0)
        self.builder.reset_envs(idx)
        return self.builder.push(self.camera.est_pos_m[idx], self.camera.est_vel_m_s[idx],
                                 self.camera.frame_t_s[idx], self.prev_action[idx], self.targets.target_m[idx], idx=idx)

    # ---- stepping ----
    def check_action(self, action: np.ndarray) -> np.ndarray:
        """The action as float32 (N, C), or InvalidActionError for NaN/inf or a wrong shape."""
        a = np.asarray(action, dtype=np.float32)
        want = (self.n_envs, self.scenario.n_coils)
        if a.shape != want:
            if a.size == want[0] * want[1]:
                a = a.reshape(want)
            else:
                raise InvalidActionError(f"action must have shape {want} (one duty per coil), got {a.shape}")
        if not np.isfinite(a).all():
            bad = np.argwhere(~np.isfinite(a))[0]
            raise InvalidActionError(
                f"action contains {a[tuple(bad)]} at env {bad[0]}, coil {bad[1]}: actions must be finite; "
                "the state was not changed"
            )
        return a

    def step(self, action: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One control period for all envs: (obs (N, obs_dim) f32, reward (N,), terminated (N,), truncated (N,)).
        No auto-reset here (the VecEnv does it)."""
        s = self.scenario
        prof = self.profile
        t0 = perf_counter() if prof is not None else 0.0
        a = np.clip(self.check_action(action), -1.0, 1.0)
        duty = a * remap_weight(self.camera.est_pos_m, s) if self.remap else a
        if self.load_adapt is not None:   # as OnnxPolicy.act: updated with this period's target and estimate
            self.load_adapt.update(self.targets.target_m, self.camera.est_pos_m, self.camera.est_vel_m_s)
            duty = self.load_adapt.apply(duty)
        if prof is not None:
            t0 = _lap(prof, "action+remap", t0)
        phys = self.physics
        contact = phys.step(duty)
        t = phys.t_s
        if prof is not None:
            t0 = _lap(prof, "physics", t0)
        meas, vel_est, _ = self.camera.observe(phys.pos_m, t)
        if prof is not None:
            t0 = _lap(prof, "camera", t0)
        target = self.targets.update(t)
        pos, vel = phys.pos_m, phys.vel_m_s
        charge_in_band = s.reward.duty_rate_cost > 0 and s.reward.duty_rate_in_band
        # one band mask for the bonus and the duty-rate cost
        in_band = band_mask(pos, target, s) if s.reward.band_bonus > 0 or charge_in_band else None
        rew = reward_fn(pos, vel, target, s, self.sigma_p, self.sigma_v_mm_s, in_band=in_band)
        if s.reward.duty_rate_cost > 0:
            held = None
            if charge_in_band and in_band is not None:   # charged once in the band for duty_rate_settle_s
                self.band_steps += 1
                self.band_steps *= in_band
                held = self.band_steps > s.reward.duty_rate_settle_s / s.control_period_s - 1e-9
            rew -= duty_rate_penalty(duty, self.prev_duty, s, held)
            self.prev_duty[...] = duty
        terminated = contact.copy() if s.episode.terminate_on_contact else np.zeros(self.n_envs, dtype=bool)
        if self.domain is not None and self.lifting.any():
            terminated &= ~self.lifting
            self.lifting &= phys.pos_m[:, -1] < s.workspace_lo_m[-1] + LIFTED_M
        if not s.walls:
            terminated |= np.any((pos < s.workspace_lo_m) | (pos > s.workspace_hi_m), axis=1)
        finite = np.isfinite(phys._pos).all(axis=0)
        if not finite.all():  # never expected; keeps a diverged env from poisoning the batch
            terminated |= ~finite
        truncated = t >= s.episode.max_time_s - 1e-9
        self.prev_action[...] = a
        if prof is not None:
            t0 = _lap(prof, "targets+reward+done", t0)
        obs = self.builder.push(meas, vel_est, self.camera.frame_t_s, a, target)
        if prof is not None:
            _lap(prof, "observation", t0)
        return obs, rew.astype(np.float32), terminated, truncated
