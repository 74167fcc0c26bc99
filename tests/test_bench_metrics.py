"""The bench's metrics on trajectories whose answer is known by construction."""

from __future__ import annotations

import math

import numpy as np

from pentabot.model.metrics import evaluate_run, overshoot_fraction, relative_mean_error, segment_starts, settle_index

EXTENT = np.array([0.06, 0.04])


def test_relative_error_is_mean_absolute_error_over_extent():
    pos = np.array([[0.0, 0.0], [0.003, -0.002], [-0.003, 0.002]])
    tgt = np.zeros_like(pos)
    np.testing.assert_allclose(relative_mean_error(pos, tgt, EXTENT), [0.002 / 0.06, (0.004 / 3) / 0.04])


def test_segments_settling_and_overshoot_of_a_known_step():
    dt = 0.01
    t = np.arange(600) * dt
    tgt = np.zeros((600, 2))
    tgt[300:] = [0.02, 0.0]  # one switch at 3 s, a 20 mm step in x
    pos = np.zeros((600, 2))
    # Ramp to 24 mm (20% overshoot) by 3.2 s, back on target from 3.4 s on.
    k = np.arange(300, 600)
    ramp = np.interp(t[k], [3.0, 3.2, 3.4], [0.0, 0.024, 0.02])
    pos[k, 0] = ramp
    assert list(segment_starts(tgt)) == [0, 300]
    m = evaluate_run(t, pos, tgt, EXTENT, band_frac=0.05, hold_s=0.5)
    first, second = m.switches
    assert first.reached and first.settle_time_s == 0.0 and math.isnan(first.speed_m_s)
    assert second.reached
    # Band is 3 mm in x: coming back from 24 mm at 20 mm/s, the ball is inside (<= 23 mm) from 3.25 s.
    assert abs(second.settle_time_s - 0.25) <= 0.011
    assert abs(second.speed_m_s - 0.02 / second.settle_time_s) < 1e-12
    assert abs(second.overshoot - 0.2) < 1e-9
    assert m.success_rate == 1.0


def test_a_target_never_held_is_not_a_success():
    t = np.arange(300) * 0.01
    tgt = np.tile([0.01, 0.0], (300, 1))
    pos = np.zeros((300, 2))
    pos[::2, 0] = 0.01  # oscillates in and out of the band to the end
    m = evaluate_run(t, pos, tgt, EXTENT, starts=np.array([0]), initial_target_m=np.zeros(2))
    assert m.success_rate == 0.0 and math.isnan(m.mean_speed_m_s)
    assert settle_index(pos - tgt, 0.05 * EXTENT) is None


def test_overshoot_counts_only_motion_past_the_target():
    pos = np.array([[0.0, 0.0], [0.005, 0.0], [0.009, 0.0]])
    assert overshoot_fraction(pos, np.zeros(2), np.array([0.01, 0.0])) == 0.0
    pos = np.array([[0.012, 0.001]])
    assert abs(overshoot_fraction(pos, np.zeros(2), np.array([0.01, 0.0])) - 0.2) < 1e-12
