"""Camera model, velocity estimator, observation builder, remapping and reward."""

from __future__ import annotations

import numpy as np
import pytest

from pentabot.model.estimator import VelocityEstimator
from pentabot.model.observation import OBS_LAYOUT_VERSION, VEL_SCALE_M_S, ObservationBuilder, observation_layout
from pentabot.model.remap import apply_remap, remap_weight
from pentabot.sim.reward import reward
from pentabot.model.scenario import load_scenario
from pentabot.sim.sensor import CameraModel


@pytest.fixture(scope="module")
def s2():
    return load_scenario("2d")


def test_camera_delivers_one_frame_late_with_stated_noise(s2):
    quiet = s2.with_overrides(camera__noise_m=0.0)
    cam = CameraModel(quiet, 1, seed=0)
    cam.reset(None, np.array([[0.0, -0.075]]))
    track = [np.array([[0.001 * k, -0.075]]) for k in range(1, 6)]
    seen = [cam.observe(p, 0.01 * k)[0].copy() for k, p in enumerate(track, 1)]
    np.testing.assert_allclose(seen[1:], track[:-1])  # latency: 1 frame at 100 fps, 10 ms
    noisy = CameraModel(s2, 4000, seed=1)
    noisy.reset(None, np.zeros((4000, 2)))
    meas, _, _ = noisy.observe(np.zeros((4000, 2)), 0.01)
    assert meas.std() == pytest.approx(s2.camera.noise_m, rel=0.05)


def test_camera_at_lower_frame_rate_holds_measurements(s2):
    slow = s2.with_overrides(camera__fps=50.0, camera__noise_m=0.0, camera__latency_frames=0)
    cam = CameraModel(slow, 1)
    cam.reset(None, np.zeros((1, 2)))
    news = [bool(cam.observe(np.full((1, 2), k * 1e-3), 0.01 * k)[2][0]) for k in range(1, 7)]
    assert news == [False, True, False, True, False, True]


def test_velocity_estimator_recovers_constant_velocity():
    est = VelocityEstimator(2, 2)
    est.reset(None, np.zeros((2, 2)), 0.0)
    v = np.array([[0.05, -0.02], [0.0, 0.1]])
    out = None
    for k in range(1, 4):
        out = est.update(v * 0.01 * k, 0.01 * k)
    assert out is not None
    np.testing.assert_allclose(out, v)
    smooth = VelocityEstimator(1, 2, smoothing=0.5)
    smooth.reset(None, np.zeros((1, 2)), 0.0)
    first = smooth.update(v[:1] * 0.01, 0.01).copy()
    np.testing.assert_allclose(first, 0.5 * v[:1])  # EMA lags the jump


def test_observation_layout_and_normalization(s2):
    b = ObservationBuilder(s2)
    assert OBS_LAYOUT_VERSION == 2 and b.version == 1  # the bench and the host build version 1
    assert b.obs_dim == len(observation_layout(s2)) == 23
    assert b.obs_dim == len(observation_layout(load_scenario("3d"))) - 16
    b.reset(1)
    corner = s2.workspace_hi_m[None]
    obs = b.push(corner, np.array([[VEL_SCALE_M_S, 0.0]]), 0.0, np.array([[0.3, -0.4]]), s2.workspace_center_m[None])
    named = dict(zip(b.layout, obs[0], strict=True))
    assert named["f0.pos_x"] == pytest.approx(1.0) and named["f0.pos_y"] == pytest.approx(1.0)
    assert named["f0.vel_x"] == pytest.approx(1.0)
    assert named["f0.act_1"] == pytest.approx(-0.4)
    assert named["err_x"] == pytest.approx(-1.0) and named["err_y"] == pytest.approx(-1.0)
    assert named["f2.pos_x"] == pytest.approx(1.0)  # first push fills all frames
    assert [named["f0.age"], named["f1.age"], named["f2.age"]] == pytest.approx([0.0, -1.0, -2.0])
    obs2 = b.push(s2.workspace_center_m[None], np.zeros((1, 2)), 0.01, np.zeros((1, 2)), s2.workspace_center_m[None])
    named2 = dict(zip(b.layout, obs2[0], strict=True))
    assert named2["f0.pos_x"] == pytest.approx(0.0) and named2["f1.pos_x"] == pytest.approx(1.0)
    assert named2["f1.act_0"] == pytest.approx(0.3)
    assert obs2.dtype == np.float32


def test_remap_weight_is_one_at_centre_and_smaller_near_a_coil(s2):
    near = s2.coil_centers_m[0] + s2.coil_axes[0] * 0.05
    w = remap_weight(np.vstack([s2.workspace_center_m, near]), s2)
    np.testing.assert_allclose(w[0], [1.0, 1.0])
    ref = np.linalg.norm(s2.workspace_center_m - s2.coil_centers_m[0])
    assert w[1, 0] == pytest.approx((0.05 / ref) ** 2)
    assert w[1, 1] == 1.0
    act = np.array([[0.8, 0.8]])
    np.testing.assert_allclose(apply_remap(act, near[None], s2), act * w[1])
    np.testing.assert_allclose(apply_remap(act, near[None], s2, enabled=False), act)


def test_reward_units(s2):
    tgt = s2.workspace_center_m[None]
    assert reward(tgt, np.zeros((1, 2)), tgt, s2)[0] == pytest.approx(1.0)
    off = tgt + [[s2.workspace_size_m[0] * 0.15, 0.0]]  # e_p = sigma_p (relative to extent)
    assert reward(off, np.zeros((1, 2)), tgt, s2, sigma_p=0.15)[0] == pytest.approx(np.exp(-0.5))
    fast = np.array([[0.05, 0.0]])  # 50 mm/s = sigma_v
    assert reward(tgt, fast, tgt, s2, sigma_v_mm_s=50.0)[0] == pytest.approx(np.exp(-0.5))
    assert reward(off, fast, tgt, s2, 0.05, 10.0)[0] < reward(off, fast, tgt, s2, 0.15, 50.0)[0]


def test_band_bonus_is_paid_only_while_every_axis_is_in_the_band(s2):
    import dataclasses

    sb = dataclasses.replace(s2, reward=dataclasses.replace(s2.reward, band_bonus=0.5, band_frac=0.05))
    tgt = np.repeat(s2.workspace_center_m[None], 3, axis=0)
    ext = s2.workspace_size_m
    pos = tgt + [[0.049 * ext[0], -0.049 * ext[1]], [0.051 * ext[0], 0.0], [0.0, -0.051 * ext[1]]]
    v = np.zeros((3, 2))
    assert np.allclose(reward(pos, v, tgt, sb) - reward(pos, v, tgt, s2), [0.5, 0.0, 0.0])


def test_duty_rate_cost_charges_the_squared_change_of_the_requested_duties(s2):
    import dataclasses

    from pentabot.sim.batch import BatchSim
    from pentabot.sim.reward import band_mask, duty_rate_penalty

    smooth = dataclasses.replace(s2, reward=dataclasses.replace(s2.reward, duty_rate_cost=2.0))
    prev = np.array([[0.5, -0.5], [0.5, -0.5]])
    duty = np.array([[0.5, -0.5], [0.8, -0.1]])   # env 1 moves both coils
    assert np.allclose(duty_rate_penalty(duty, prev, smooth), [0.0, 2.0 * (0.3**2 + 0.4**2)])
    assert np.allclose(duty_rate_penalty(duty, prev, s2), 0.0)   # off by default
    # duty_rate_in_band: charged only while the ball is in the band (band_mask, the bonus's band)
    held = dataclasses.replace(smooth, reward=dataclasses.replace(smooth.reward, duty_rate_in_band=True))
    tgt = np.repeat(s2.workspace_center_m[None], 2, axis=0)
    pos = tgt + [[0.0, 0.0], [0.0, 0.06 * s2.workspace_size_m[1]]]   # env 1 is out of the band
    assert list(band_mask(pos, tgt, held)) == [True, False]
    moved = np.array([[0.8, -0.1], [0.8, -0.1]])
    assert np.allclose(duty_rate_penalty(moved, prev, held, band_mask(pos, tgt, held)), [0.5, 0.0])
    with pytest.raises(ValueError, match="band mask"):
        duty_rate_penalty(moved, prev, held)
    # In the training envs: a step that keeps the holding duty costs nothing, one that jumps pays for it.
    plain, costly = BatchSim(s2, 4, seed=5), BatchSim(smooth, 4, seed=5)
    plain.reset()
    costly.reset()
    np.testing.assert_allclose(costly.prev_duty, plain.physics.current_a / plain.physics.amp_per_duty_env(
        np.arange(4)), rtol=1e-9)   # at reset: the duties holding the ball
    hold = costly.prev_action.copy()
    _, r_plain, _, _ = plain.step(hold)
    _, r_costly, _, _ = costly.step(hold)
    np.testing.assert_allclose(r_costly, r_plain, atol=1e-4)   # only the remap weight moved with the ball
    jump = np.clip(hold + 0.5, -1, 1)
    _, r_plain, _, _ = plain.step(jump)
    _, r_costly, _, _ = costly.step(jump)
    assert np.all(r_plain - r_costly > 0.1)


def test_duty_rate_settle_s_leaves_the_braking_into_the_band_free(s2):
    """With duty_rate_in_band and duty_rate_settle_s the training envs charge a change of the
    duties only once the ball has been in the band that long (a hold start is in the band)."""
    import dataclasses

    from pentabot.sim.batch import BatchSim

    def sim(settle_s: float) -> BatchSim:
        r = dataclasses.replace(s2.reward, duty_rate_cost=50.0, duty_rate_in_band=True, duty_rate_settle_s=settle_s)
        b = BatchSim(dataclasses.replace(s2, reward=r), 4, seed=5)
        b.reset()
        b.targets.target_m[:] = b.physics.pos_m   # hold where the ball is: in the band
        return b

    plain = BatchSim(s2, 4, seed=5)
    plain.reset()
    plain.targets.target_m[:] = plain.physics.pos_m
    early, settled = sim(0.05), sim(0.0)
    hold = plain.prev_action.copy()
    jump = np.clip(hold + 0.05, -1, 1)   # small: the ball stays in the band
    costs = []
    for k in range(8):
        a = hold if k % 2 else jump
        _, r0, _, _ = plain.step(a)
        _, r1, _, _ = early.step(a)
        _, r2, _, _ = settled.step(a)
        costs.append((float(np.mean(r0 - r1)), float(np.mean(r0 - r2))))
    assert all(c[1] > 0.1 for c in costs)             # settle 0: charged from the first period in the band
    assert all(abs(c[0]) < 1e-6 for c in costs[:4])   # settle 50 ms: the first 4 periods are free ...
    assert all(c[0] > 0.1 for c in costs[5:])         # ... from the 5th in a row it is charged


def test_version_2_appends_the_error_integral_and_the_average_action(s2):
    from pentabot.model.observation import EMA_TAU_S, INT_ERR_CLIP, INT_GAIN_S, INT_LEAK_S

    b1, b2 = ObservationBuilder(s2), ObservationBuilder(s2, version=2)
    assert b2.obs_dim == b1.obs_dim + 4 == len(observation_layout(s2, 2)) == 27
    assert observation_layout(s2, 2)[-4:] == ["int_x", "int_y", "ema_act_0", "ema_act_1"]
    b1.reset(2)
    b2.reset(2)
    dt = s2.control_period_s
    target = s2.workspace_center_m[None].repeat(2, 0)
    pos = target.copy()
    pos[:, 0] -= 0.1 * s2.workspace_half_m[0]  # err_x = +0.1 (relative to the half size)
    pos[1, 1] -= 1.0 * s2.workspace_half_m[1]  # env 1: err_y = 1.0, clipped in the integral
    act = np.array([[0.5, -0.5], [0.2, 0.1]])
    integ, ema = np.zeros(2), act[:, 0].copy()
    for k in range(50):
        o1 = b1.push(pos, np.zeros((2, 2)), k * dt, act, target)
        o2 = b2.push(pos, np.zeros((2, 2)), k * dt, act, target)
        np.testing.assert_array_equal(o2[:, :23], o1)  # version 2 starts with version 1
        if k:
            integ = integ * np.exp(-dt / INT_LEAK_S) + 0.1 * dt / INT_GAIN_S
        np.testing.assert_allclose(o2[:, 23], integ, rtol=1e-4)
        np.testing.assert_allclose(o2[1, 24], 0.0 if k == 0 else o2[0, 23] * INT_ERR_CLIP / 0.1, rtol=1e-4)
        np.testing.assert_allclose(o2[:, 25], ema, rtol=1e-5)
    o2 = b2.push(pos, np.zeros((2, 2)), 50 * dt, act + 1.0, target)  # an action step: the average moves by alpha
    np.testing.assert_allclose(o2[:, 25] - ema, 1.0 - np.exp(-dt / EMA_TAU_S), rtol=1e-4)
    # reset_envs restarts env 0 only: its integral is 0 again, env 1 keeps its own
    b2.reset_envs(np.array([0]))
    o2 = b2.push(pos, np.zeros((2, 2)), 51 * dt, act, target)
    assert o2[0, 23] == 0.0 and o2[1, 23] > 0.0


def test_version_3_appends_the_position_and_action_history(s2):
    """Version 3 = version 2 + f0.pos and f0.act of the observations 3 .. 2 + HISTORY_STEPS
    steps ago, newest first; a (re)start fills the history with that first observation."""
    from pentabot.model.observation import HISTORY_STEPS, N_FRAMES

    b2, b3 = ObservationBuilder(s2, version=2), ObservationBuilder(s2, version=3)
    per = s2.dim + s2.n_coils
    assert b3.obs_dim == b2.obs_dim + HISTORY_STEPS * per == len(observation_layout(s2, 3))
    assert observation_layout(s2, 3)[b2.obs_dim:b2.obs_dim + per] == ["h3.pos_x", "h3.pos_y", "h3.act_0", "h3.act_1"]
    n = 3
    b2.reset(n)
    b3.reset(n)
    rng = np.random.default_rng(4)
    dt, seen = s2.control_period_s, []
    for k in range(20):
        pos = s2.workspace_center_m + rng.uniform(-0.01, 0.01, (n, 2))
        act, tgt = rng.uniform(-1, 1, (n, 2)), s2.workspace_center_m[None].repeat(n, 0)
        if k == 12:   # env 1 starts over: its history is its new first observation again
            b2.reset_envs(np.array([1]))
            b3.reset_envs(np.array([1]))
        o2 = b2.push(pos, np.zeros((n, 2)), k * dt, act, tgt)
        o3 = b3.push(pos, np.zeros((n, 2)), k * dt, act, tgt)
        np.testing.assert_array_equal(o3[:, :b2.obs_dim], o2)   # version 3 starts with version 2
        now = np.concatenate([o2[:, 0:2], o2[:, 5:7]], axis=1)   # f0.pos, f0.act
        seen.append(now)
        hist = o3[:, b2.obs_dim:].reshape(n, HISTORY_STEPS, per)
        for j in range(HISTORY_STEPS):
            lag = N_FRAMES + j
            for e in range(n):
                start = 12 if (e == 1 and k >= 12) else 0
                want = seen[max(k - lag, start)][e]
                np.testing.assert_array_equal(hist[e, j], want, err_msg=f"step {k} env {e} lag {lag}")


def test_few_env_block_path_gives_the_same_bits_as_the_many_env_column_path() -> None:
    """ObservationBuilder.push computes few envs (the host's one) in blocks and many column by
    column: the same observations, bit for bit, through resets and pushes of a subset."""
    from pentabot.model import observation as ob
    from pentabot.model.scenario import load_scenario

    for name in ("2d", "3d"):
        scn = load_scenario(name)
        n = ob.BLOCK_MAX_ENVS + 9
        rng = np.random.default_rng(7)
        many = ob.ObservationBuilder(scn, version=2)
        many.reset(n)
        ones = [ob.ObservationBuilder(scn, version=2) for _ in range(n)]
        for b in ones:
            b.reset(1)
        pos = vel = t = act = tgt = np.zeros(0)
        for step in range(6):
            pos = scn.workspace_center_m + rng.uniform(-0.02, 0.02, (n, scn.dim))
            vel = rng.normal(0, 0.1, (n, scn.dim))
            t = step * scn.control_period_s + rng.uniform(0, 1e-3, n)
            act = rng.uniform(-1, 1, (n, scn.n_coils))
            tgt = scn.workspace_center_m + rng.uniform(-0.02, 0.02, (n, scn.dim))
            if step == 3:
                many.reset_envs(np.array([2, 5]))
                ones[2].reset_envs(np.array([0]))
                ones[5].reset_envs(np.array([0]))
            got = many.push(pos, vel, t, act, tgt)
            for i, b in enumerate(ones):
                one = b.push(pos[i:i + 1], vel[i:i + 1], t[i:i + 1], act[i:i + 1], tgt[i:i + 1])
                assert one.dtype == np.float32
                np.testing.assert_array_equal(one[0], got[i], err_msg=f"{name} step {step} env {i}")
        # a subset of envs (idx) takes the block path in a many-env builder
        idx = np.array([1, 4, 7])
        sub = many.push(pos[idx], vel[idx], t[idx] + 0.01, act[idx], tgt[idx], idx=idx)
        for j, i in enumerate(idx):
            one = ones[i].push(pos[i:i + 1], vel[i:i + 1], t[i:i + 1] + 0.01, act[i:i + 1], tgt[i:i + 1])
            np.testing.assert_array_equal(one[0], sub[j])


def test_velocity_estimator_one_track_path_gives_the_same_bits() -> None:
    """update_one (the host's plain-float path) against update (the batched path), with
    smoothing, repeated time stamps and irregular frame times."""
    rng = np.random.default_rng(3)
    for smoothing in (0.0, 0.37):
        a = VelocityEstimator(1, 3, smoothing=smoothing)
        b = VelocityEstimator(1, 3, smoothing=smoothing)
        p0 = rng.normal(size=3)
        a.reset(None, p0[None], 0.0)
        b.reset(None, p0[None], 0.0)
        t = 0.0
        for k in range(40):
            t += 0.0 if k % 7 == 3 else rng.uniform(0.5e-3, 12e-3)
            p = rng.normal(size=3)
            want = a.update(p[None], t)[0].copy()
            got = b.update_one(p, t)
            np.testing.assert_array_equal(got, want)
            np.testing.assert_array_equal(b.prev_pos, a.prev_pos)
            np.testing.assert_array_equal(b.prev_t, a.prev_t)


def test_2d_pixel_to_world_in_floats_matches_the_inverse_homography() -> None:
    from pentabot.host.calibration import calibrate_with_balls
    from pentabot.model.scenario import load_scenario
    from pentabot.sil.sim_camera import SimCamera

    scn = load_scenario("2d")
    cal = calibrate_with_balls(SimCamera(scn, seed=2, size=(320, 240)), scn)
    inv = np.linalg.inv(cal.views[0].matrix)
    for u, v in ((10.5, 20.25), (160.0, 120.0), (300.9, 5.1)):
        h = inv @ np.array([u, v, 1.0])
        got = cal.pixel_to_world([(u, v)])
        assert got is not None
        np.testing.assert_allclose(got, h[:2] / h[2], rtol=1e-12, atol=1e-15)


def test_field_polynomials_by_horner_are_numpys_polyval() -> None:
    """The field model evaluates its multipole polynomials by its own Horner rule (no
    numpy.polynomial objects per call): the same bits as numpy's polyval."""
    from numpy.polynomial import polynomial as npoly

    from pentabot.model import field

    s = np.linspace(-1.0, 1.0, 41).reshape(1, -1)
    for _order, alpha, beta in field._POLYS:
        for poly in (alpha, beta, alpha.deriv(), beta.deriv()):
            np.testing.assert_array_equal(field._polyval(poly.coef, s), npoly.polyval(s, poly.coef))
            np.testing.assert_array_equal(field._polyval(poly.coef, s), poly(s))


@pytest.mark.parametrize("name", ["2d", "3d"])
def test_push_one_is_push_bit_for_bit(name):
    """The host's one-env path (Python floats) gives push's float32 values exactly: across
    resets (the first frame fills all three), NaN, irregular frame times, and interleaved with
    push on the same builder (their state is one)."""
    s = load_scenario(name)
    ref, fast = ObservationBuilder(s), ObservationBuilder(s)
    rng = np.random.default_rng(0)
    t = 0.0
    for k in range(400):
        if k % 97 == 0:
            ref.reset(1)
            fast.reset(1)
        if k == 150:
            ref.reset_envs(np.array([0]))
            fast.reset_envs(np.array([0]))
        pos = s.workspace_center_m + rng.normal(size=s.dim) * rng.choice([1e-4, 0.02, 0.3])
        vel = rng.normal(size=s.dim) * 0.1
        act = rng.uniform(-1, 1, s.n_coils)
        tgt = s.workspace_center_m + rng.normal(size=s.dim) * 0.01
        t += s.control_period_s * rng.uniform(0.3, 3.0)
        if k == 250:
            pos[0] = np.nan
        want = ref.push(pos[None], vel[None], np.array([t]), act[None], tgt[None])[0]
        if k % 50 == 7:   # the general path on the fast builder too, now and then
            got = fast.push(pos[None], vel[None], np.array([t]), act[None], tgt[None])[0]
        else:
            got = fast.push_one(pos, vel, t, act, tgt)
        assert got.dtype == np.float32 and got.shape == want.shape
        assert np.array_equal(got.view(np.uint32), want.view(np.uint32)), k
    two = ObservationBuilder(s)
    two.reset(2)
    z = np.zeros(s.dim)
    with pytest.raises(ValueError, match="one env"):
        two.push_one(z, z, 0.0, np.zeros(s.n_coils), z)


@pytest.mark.parametrize("name, n_envs, version", [("2d", 1, 2), ("3d", 1, 2), ("3d", 8, 2), ("2d", 1, 3),
                                                   ("3d", 8, 3)])
def test_extension_of_all_envs_is_the_indexed_path_bit_for_bit(name, n_envs, version):
    """extend(obs) (all envs: the host's path, in place) equals extend(obs, idx=all) (the
    general path) bit for bit, through resets, per-env restarts, NaN and large values."""
    from pentabot.model.observation import ObservationExtension, observation_dim

    s = load_scenario(name)
    fast, ref = ObservationExtension(s, n_envs, version), ObservationExtension(s, n_envs, version)
    everyone = np.arange(n_envs)
    rng = np.random.default_rng(1)
    for k in range(600):
        if k % 250 == 0:
            fast.reset(n_envs)
            ref.reset(n_envs)
        if k % 170 == 5:
            some = everyone[: max(1, n_envs // 2)]
            fast.reset_envs(some)
            ref.reset_envs(some)
        base = (rng.normal(size=(n_envs, observation_dim(s, 1))) * rng.choice([0.01, 0.3, 2.0, 50.0]))
        base = base.astype(np.float32)
        if k == 333:
            base[0, -1] = np.nan
        got, want = fast.extend(base), ref.extend(base, idx=everyone)
        assert np.array_equal(got.view(np.uint32), want.view(np.uint32)), k
        assert np.array_equal(fast.integral.view(np.uint32), ref.integral.view(np.uint32))
        assert np.array_equal(fast.ema.view(np.uint32), ref.ema.view(np.uint32))
        assert np.array_equal(fast.history.view(np.uint32), ref.history.view(np.uint32))


@pytest.mark.parametrize("name, version", [("2d", 2), ("3d", 2), ("2d", 3), ("3d", 3)])
def test_extension_of_one_env_in_floats_is_the_array_path_bit_for_bit(name, version):
    """extend_one (a policy on the host, every cycle: Python floats rounded to float32) equals
    extend (numpy float32) bit for bit, through resets, NaN, huge values (inf) and clipping, and
    PolicyObservation.into writes what PolicyObservation gives."""
    from pentabot.model.observation import ObservationExtension, PolicyObservation, observation_dim

    s = load_scenario(name)
    fast, ref = ObservationExtension(s, 1, version), ObservationExtension(s, 1, version)
    pol_fast, pol_ref = PolicyObservation(s, version), PolicyObservation(s, version)
    row = np.zeros(observation_dim(s, version), np.float32)
    rng = np.random.default_rng(2)
    for k in range(600):
        if k % 250 == 0:
            for e in (fast, ref):
                e.reset(1)
            for p in (pol_fast, pol_ref):
                p.reset()
        base = (rng.normal(size=(1, observation_dim(s, 1))) * rng.choice([0.01, 0.3, 2.0, 50.0])).astype(np.float32)
        if k == 333:
            base[0, -1] = np.nan
        if k in (334, 335):   # act - ema past float32's range: inf, as numpy
            base[0, 2 * s.dim + 1:2 * s.dim + 1 + s.n_coils] = 3.4e38 if k == 335 else -3.4e38
        with np.errstate(over="ignore", invalid="ignore"):   # inf - inf: NaN on both paths
            want = ref.extend(base)[0, base.shape[1]:]
            want_pol = pol_ref(base[0]).reshape(-1)
        got = np.array(fast.extend_one(base[0].tolist()), np.float32)
        assert np.array_equal(got.view(np.uint32), want.view(np.uint32)), k
        assert np.array_equal(fast.integral.view(np.uint32), ref.integral.view(np.uint32))
        assert np.array_equal(fast.ema.view(np.uint32), ref.ema.view(np.uint32))
        assert np.array_equal(fast.history.view(np.uint32), ref.history.view(np.uint32))
        pol_fast.into(base[0], row)
        assert np.array_equal(row.view(np.uint32), want_pol.view(np.uint32)), k
    with pytest.raises(ValueError, match="width"):
        fast.extend_one([0.0])
