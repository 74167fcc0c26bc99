"""The reward (SPEC §5): r = alpha exp(-e_p^2 / (2 sigma_p^2) - v^2 / (2 sigma_v^2)).

Units, chosen so that the paper's curriculum (sigma_p, sigma_v) = (0.15, 50), (0.1, 30),
(0.05, 10) is sensible: e_p is the norm of the position error divided per axis by the
workspace extent (the paper's relative-error metric; 0.05 is 3 mm in x on the 2D rig), v is
the ball's speed in mm/s. Sigmas are settable at run time for the curriculum.

With `band_bonus` > 0 (scenario [reward]) the reward adds that bonus on every step where each
axis error is within `band_frac` of its extent: the bench's "time in band", rewarded directly.

With `duty_rate_cost` > 0 the reward loses that cost times the squared change of the duties the
coils are asked for (`duty_rate_penalty`, summed over coils, per control period): a policy that
chatters, harmless while the load gain is near 1, saturates the drive once a heavy load doubles
its duties (the 1 g transport), and on a rig it heats the coils and rings the driver."""

from __future__ import annotations

import numpy as np

from pentabot.model.scenario import Scenario


def band_mask(pos_m: np.ndarray, target_m: np.ndarray, scenario: Scenario) -> np.ndarray:
    """Per env (N,) bool: every axis error within `band_frac` of that axis's extent (the bench's band)."""
    err = (np.asarray(pos_m) - np.asarray(target_m)) * (1.0 / np.asarray(scenario.workspace_size_m))
    return np.all(np.abs(err) <= scenario.reward.band_frac, axis=1)


def reward(pos_m: np.ndarray, vel_m_s: np.ndarray, target_m: np.ndarray, scenario: Scenario,
           sigma_p: float | None = None, sigma_v_mm_s: float | None = None, alpha: float | None = None,
           in_band: np.ndarray | None = None) -> np.ndarray:
    """Reward per env (N,) for positions/targets (N, D) in m and velocities (N, D) in m/s;
    sigma_p / sigma_v_mm_s / alpha default to scenario.reward. `in_band`: band_mask of the same
    positions if the caller has it already (the training envs also need it for duty_rate_in_band)."""
    sp = scenario.reward.sigma_p if sigma_p is None else sigma_p
    sv = scenario.reward.sigma_v_mm_s if sigma_v_mm_s is None else sigma_v_mm_s
    a_ = scenario.reward.alpha if alpha is None else alpha
    pos, tgt, vel = np.asarray(pos_m), np.asarray(target_m), np.asarray(vel_m_s)
    expo = np.zeros(pos.shape[0])
    tmp = np.empty(pos.shape[0])
    bonus = scenario.reward.band_bonus
    if bonus > 0 and in_band is None:
        in_band = band_mask(pos, tgt, scenario)
    # per axis with 1-D ops (fast for large N)
    for a in range(pos.shape[1]):
        np.subtract(pos[:, a], tgt[:, a], out=tmp)
        tmp *= 1.0 / scenario.workspace_size_m[a]
        tmp *= tmp
        tmp *= 1.0 / (2.0 * sp * sp)
        expo += tmp
        np.multiply(vel[:, a], vel[:, a], out=tmp)
        tmp *= 1e6 / (2.0 * sv * sv)  # (m/s)^2 -> (mm/s)^2
        expo += tmp
    np.negative(expo, out=expo)
    np.exp(expo, out=expo)
    expo *= a_
    if bonus > 0 and in_band is not None:
        expo += bonus * in_band
    return expo


def duty_rate_penalty(duty: np.ndarray, prev_duty: np.ndarray, scenario: Scenario,
                      in_band: np.ndarray | None = None) -> np.ndarray:
    """Per env (N,): duty_rate_cost * sum over coils of (duty - prev_duty)^2, for the requested
    duties (N, C) of this and the previous control period (after remap and load gain, before the
    drive clips them: a request beyond the rails costs too). With `duty_rate_in_band` the cost is
    charged only where `in_band` is true: band_mask, held for `duty_rate_settle_s` in the training
    envs (BatchSim), so braking into the band is free: hold smoothly, move decisively."""
    d = np.asarray(duty, dtype=float) - np.asarray(prev_duty, dtype=float)
    cost = scenario.reward.duty_rate_cost * np.einsum("ij,ij->i", d, d)
    if scenario.reward.duty_rate_in_band:
        if in_band is None:
            raise ValueError("duty_rate_in_band needs the band mask (band_mask)")
        cost *= in_band
    return cost
