"""The ball tracker (model/estimator.BallTracker) and the baselines' latency predictor
(model/controllers/predictor.LatencyPredictor): outliers rejected and a real jump re-acquired,
noise reduced against the raw detections, the prediction over the latency exact for the
commanded accelerations; and the host's estimator is the same tracker."""

from __future__ import annotations

import numpy as np
import pytest

from pentabot.model.controllers.predictor import LatencyPredictor
from pentabot.model.estimator import BallTracker, TrackerSettings, VelocityEstimator, alpha_beta_gains, make_tracker
from pentabot.model.scenario import load_scenario

T = 0.01


def _tracker(noise_m: float = 2e-4, n: int = 1, dim: int = 2) -> BallTracker:
    return BallTracker(n, dim, TrackerSettings(frame_period_s=T, noise_m=noise_m))


def test_gains_span_smoothing_to_finite_difference():
    alpha, beta = alpha_beta_gains(np.array([1e4, 1.0, 0.01]))
    assert alpha[0] == pytest.approx(1.0, abs=1e-3) and beta[0] == pytest.approx(2.0, abs=2e-2)
    assert alpha[0] > alpha[1] > alpha[2] > 0 and beta[0] > beta[1] > beta[2] > 0
    assert alpha[1] == pytest.approx(0.75) and beta[1] == pytest.approx(0.5)  # Kalata, lambda = 1


def test_outlier_is_rejected_and_a_real_jump_reacquired():
    tr = _tracker()
    v = np.array([0.05, -0.02])
    tr.reset(None, np.zeros((1, 2)), 0.0, v[None])
    p = np.zeros(2)
    for k in range(1, 40):
        p = v * T * k
        z = p + np.array([0.02, 0.015]) if k == 20 else p   # one false detection, 25 mm off
        pos, _ = tr.update(z[None], k * T)
        assert np.abs(pos[0] - p).max() < 2e-4, f"frame {k}: the outlier moved the track"
    assert tr.rejected_total[0] == 1 and tr.reacquired_total[0] == 0
    # the ball really is somewhere else now (a knock, a track lost): after reacquire_frames
    # rejects in a row the track restarts there, with the rejected detections' velocity
    jump = np.array([-0.01, 0.012])
    seen, vel = [], np.zeros((1, 2))
    for k in range(40, 40 + tr.settings.reacquire_frames + 3):
        z = v * T * k + jump
        pos, vel = tr.update(z[None], k * T)
        seen.append(np.abs(pos[0] - z).max())
    n = tr.settings.reacquire_frames
    assert min(seen[: n - 1]) > 5e-3                           # first taken for outliers
    assert max(seen[n - 1:]) < 1e-4 and tr.reacquired_total[0] == 1
    np.testing.assert_allclose(vel[0], v, atol=1e-6)


def test_noise_is_reduced_against_raw_detections_and_its_size_found():
    rng = np.random.default_rng(0)
    sigma, n = 1e-3, 64                                   # 1 mm camera noise; 64 seeded tracks
    tr = _tracker(noise_m=2e-4, n=n)                      # told 0.2 mm: it must find the 1 mm itself
    fd = VelocityEstimator(n, 2)
    t = np.arange(400) * T
    true_p = 0.004 * np.stack([np.sin(3 * t), np.cos(2 * t)], axis=1)        # a slow, accelerating path
    true_v = 0.004 * np.stack([3 * np.cos(3 * t), -2 * np.sin(2 * t)], axis=1)
    z0 = true_p[0] + sigma * rng.standard_normal((n, 2))
    tr.reset(None, z0, 0.0, true_v[0])
    fd.reset(None, z0, 0.0, np.tile(true_v[0], (n, 1)))
    err_p, err_v, raw_p, raw_v = [], [], [], []
    for k in range(1, len(t)):
        z = true_p[k] + sigma * rng.standard_normal((n, 2))
        pos, vel = tr.update(z, t[k])
        fv = fd.update(z, t[k])
        if k > 150:
            err_p.append(pos - true_p[k])
            err_v.append(vel - true_v[k])
            raw_p.append(z - true_p[k])
            raw_v.append(fv - true_v[k])
    rms = [float(np.sqrt(np.mean(np.square(x)))) for x in (err_p, err_v, raw_p, raw_v)]
    assert rms[0] < 0.8 * rms[2], rms          # position: better than the raw detection
    assert rms[1] < 0.35 * rms[3], rms         # velocity: far better than the finite difference
    assert np.median(tr.noise_m) == pytest.approx(sigma, rel=0.2)


def test_dropped_frames_keep_the_estimate_and_predict_across_the_gap():
    tr = _tracker(noise_m=1e-4)
    v = np.array([0.1, 0.0])
    tr.reset(None, np.zeros((1, 2)), 0.0, v[None])
    for k in range(1, 10):
        tr.update((v * T * k)[None], k * T)
    before = tr.pos.copy()
    tr.update(np.full((1, 2), 9.0), 10 * T, new=np.array([False]))          # no frame: nothing changes
    np.testing.assert_array_equal(tr.pos, before)
    pos, _ = tr.update((v * T * 12)[None], 12 * T)                          # two frames later: accepted
    np.testing.assert_allclose(pos[0], v * T * 12, atol=1e-9)
    assert tr.rejected_total[0] == 0


def test_latency_predictor_is_exact_for_the_commanded_accelerations():
    rng = np.random.default_rng(1)
    steps = 3
    pred = LatencyPredictor(2, T, steps * T, T)
    p, v = np.zeros(2), np.array([0.02, -0.01])
    states = [(p.copy(), v.copy())]
    for _ in range(20):
        a = rng.uniform(-20, 20, 2)        # zero-order hold over one period
        pred.push(a)
        p, v = p + v * T + 0.5 * a * T * T, v + a * T
        states.append((p.copy(), v.copy()))
    p_frame, v_frame = states[-1 - steps]   # what the camera shows: the state `steps` periods ago
    p_now, v_now = pred.predict(p_frame, v_frame)
    np.testing.assert_allclose(p_now, p, atol=1e-12)
    np.testing.assert_allclose(v_now, v, atol=1e-12)
    naive = p_frame + v_frame * steps * T
    assert np.abs(naive - p).max() > 1e-4   # p + v L misses the controller's own acceleration
    # the tracker's input: the command that acted over the next frame's interval (the next
    # frame shows the state steps - 1 periods ago, the one before it `steps` ago)
    _, v_prev = states[-steps - 2]
    _, v_next = states[-steps - 1]
    np.testing.assert_allclose(pred.frame_accel_m_s2(), (v_next - v_prev) / T, atol=1e-9)


def test_host_estimator_is_the_scenarios_tracker():
    s = load_scenario("2d")
    assert isinstance(make_tracker(s), BallTracker)
    assert make_tracker(s.with_overrides(camera__tracker=False)) is None


def test_closed_loop_rides_through_false_detections():
    from pentabot.model.controllers.model_based import ModelBasedController
    from pentabot.sim.closed_loop import run_bench

    nominal = load_scenario("2d")
    plant = nominal.with_overrides(camera__outlier_prob=0.05)   # 5 % false detections, anywhere in the box
    tracked = run_bench(plant, ModelBasedController(nominal), seed=3, switches=2, dwell_s=1.0)
    raw = run_bench(plant, ModelBasedController(nominal.with_overrides(camera__tracker=False)), seed=3, switches=2,
                    dwell_s=1.0)
    assert tracked.metrics.success_rate == 1.0 and tracked.contact_steps == 0
    assert raw.metrics.time_in_band < tracked.metrics.time_in_band - 0.1, (raw.metrics, tracked.metrics)


def test_one_track_fast_path_matches_the_vectorized_filter():
    """The host's plain-float update_one gives what the vectorized update gives (outliers, drops,
    re-acquisition and the noise follower included)."""
    rng = np.random.default_rng(5)
    a, b = _tracker(noise_m=3e-4, dim=3), _tracker(noise_m=3e-4, dim=3)
    start = np.zeros((1, 3))
    a.reset(None, start, 0.0)
    b.reset(None, start, 0.0)
    t = 0.0
    for k in range(400):
        t += T * (2 if rng.random() < 0.05 else 1)          # a dropped frame now and then
        z = np.array([0.01 * np.sin(2 * t), 0.02 * t, 0.0]) + 8e-4 * rng.standard_normal(3)
        if rng.random() < 0.03:
            z = z + rng.uniform(-0.02, 0.02, 3)            # a false detection
        if 300 <= k < 305:
            z = z + 0.015                                   # a real jump: re-acquired
        acc = rng.normal(0, 2, 3) if k % 2 else None
        pa, va = a.update(z[None], t, None, None if acc is None else acc[None])
        pb, vb = b.update_one(z if k % 3 else z.tolist(), t, acc)   # an array or a list of floats
        np.testing.assert_allclose(pb, pa[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(vb, va[0], rtol=0, atol=1e-9)
        # update_one writes its float mirrors through: the arrays stay current
        assert (b.prev_t[0], b.rejects[0], b._accepted[0]) == (a.prev_t[0], a.rejects[0], a._accepted[0])
        assert b.noise_m[0] == pytest.approx(a.noise_m[0], rel=1e-12)
    np.testing.assert_allclose(b.noise_m, a.noise_m, rtol=1e-12)
    assert a.rejected_total[0] == b.rejected_total[0] > 5 and a.reacquired_total[0] == b.reacquired_total[0] >= 1


def test_one_track_float_state_and_the_arrays_agree_when_mixed():
    """update_one keeps the track's state in floats between calls; pos/vel, update() and reset()
    see it (written back first): a run that mixes them equals one through update() alone."""
    rng = np.random.default_rng(7)
    a, b = _tracker(), _tracker()
    a.reset(None, np.zeros((1, 2)), 0.0)
    b.reset(None, np.zeros((1, 2)), 0.0)
    t = 0.0
    for k in range(200):
        t += T
        z = np.array([0.01 * np.sin(3 * t), 0.005 * t]) + 3e-4 * rng.standard_normal(2)
        if k % 37 == 11:
            z = z + 0.03                                    # an outlier (re-acquired after a few)
        pa, va = a.update(z[None], t)
        if k % 3 == 0:
            pb, vb = b.update(z[None], t)                   # the array path on the float state
            pb, vb = pb[0], vb[0]
        else:
            pb, vb = b.update_one(z, t)
        np.testing.assert_array_equal(pb, pa[0])
        np.testing.assert_array_equal(vb, va[0])
        np.testing.assert_array_equal(b.pos, a.pos)
        if k == 120:
            a.reset(None, z[None], t)
            b.reset(None, z[None], t)
    assert a.rejected_total[0] == b.rejected_total[0] > 0 and a.noise_m[0] == b.noise_m[0]


def test_reference_shaper_respects_its_limits_and_follows_a_path():
    from pentabot.model.controllers.reference import ReferenceShaper

    sh = ReferenceShaper(2, T, accel_m_s2=5.0, up_accel_m_s2=2.0, gain_1_s=30.0)
    start, target = np.array([0.0, 0.0]), np.array([0.02, 0.015])
    refs, accels = [], []
    for _ in range(150):
        r, _, a = sh.step(target, start)
        refs.append(r)
        accels.append(a)
    refs, accels = np.array(refs), np.array(accels)
    assert np.all(accels[:, 0] <= 5.0 + 1e-12) and np.all(accels[:, 1] <= 2.0 + 1e-12)  # up is limited harder
    assert np.all(refs <= target + 1e-6)                                                  # no overshoot
    assert np.abs(refs[-1] - target).max() < 1e-4                                         # there in 1.5 s
    # a target moving along a path (less than JUMP_M per period) is followed without a lag
    sh.reset()
    v = np.array([0.03, -0.02])
    r = rv = np.zeros(2)
    for k in range(200):
        r, rv, _ = sh.step(v * T * k, np.zeros(2))
    np.testing.assert_allclose(rv, v, atol=1e-6)
    np.testing.assert_allclose(r, v * T * 199, atol=1e-5)
