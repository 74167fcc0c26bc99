"""The plant parameters the robustness bench varies and identification writes: per-coil gain,
R and L, drag scale, the finite-coil field, camera drops and outliers; validated on load, and
honoured alike by the single-point field functions, the batched physics and the envs."""

from __future__ import annotations

import numpy as np
import pytest

from pentabot.errors import ConfigError
from pentabot.model import coil_field, field
from pentabot.model.scenario import SCENARIO_DIR, from_dict, load_scenario
from pentabot.config import load_file
from pentabot.sim.batch import BatchSim
from pentabot.sim.physics import BallPhysics
from pentabot.sim.sensor import CameraModel


def _points(scn, n=12, seed=0):
    rng = np.random.default_rng(seed)
    return scn.workspace_center_m + rng.uniform(-1, 1, (n, scn.dim)) * scn.workspace_half_m


def test_k_scale_is_a_per_coil_current_gain():
    s = load_scenario("2d")
    scaled = s.with_overrides(coil_k_scale=[0.8, 1.15])
    pos = _points(s)
    cur = np.tile([0.7, -0.9], (len(pos), 1))
    np.testing.assert_allclose(field.magnetic_force(pos, cur, scaled), field.magnetic_force(pos, cur * [0.8, 1.15], s),
                               rtol=1e-10)
    both = s.with_overrides(coil_k_scale=[1.2, 1.2])
    np.testing.assert_allclose(field.magnetic_force(pos, cur, both), 1.2 * field.magnetic_force(pos, cur, s),
                               rtol=1e-10)


def test_batched_physics_honours_per_coil_driver_and_field():
    base = load_scenario("3d")
    s = base.with_overrides(coil_k_scale=[1.1, 0.9, 1.0, 1.05, 0.95], coil_r_ohm_by_coil=[24, np.nan, 36, 30, 30],
                            coil_l_h_by_coil=[0.035, np.nan, np.nan, 0.065, np.nan], field_model__model="finite",
                            fluid__drag_scale=1.5)
    np.testing.assert_allclose(s.coil_r_each_ohm, [24, 30, 36, 30, 30])
    assert s.coil_tau_each_s[3] == pytest.approx(0.065 / 30)
    pos = _points(s, 3)
    ph = BallPhysics(s, 3)
    cur0 = np.tile(s.polarity * 0.4, (3, 1))
    ph.reset(pos_m=pos, current_a=cur0)
    duty = np.tile(s.polarity * 0.3, (3, 1))
    ph.step(duty, 0.001)
    # one sub-step: exact R-L update per coil, then the force of the single-point path
    i_ss = duty * s.amp_per_duty_each
    want_i = i_ss + (cur0 - i_ss) * np.exp(-0.001 / s.coil_tau_each_s)
    np.testing.assert_allclose(ph.current_a, want_i, rtol=1e-12)
    acc = (field.net_static_force(pos, want_i, s)) / s.effective_mass_kg
    np.testing.assert_allclose(ph.vel_m_s, acc * 0.001, rtol=1e-9, atol=1e-12)


def test_drag_scale_multiplies_both_drag_terms():
    s = load_scenario("2d")
    t = s.with_overrides(fluid__drag_scale=0.6)
    assert t.linear_drag_n_s_m == pytest.approx(0.6 * s.linear_drag_n_s_m)
    assert t.quadratic_drag_n_s2_m2 == pytest.approx(0.6 * s.quadratic_drag_n_s2_m2)


@pytest.mark.parametrize("edit, key", [
    (lambda d: d["coils"][1].update(k_scale=0.0), "coils[1].k_scale"),
    (lambda d: d["coils"][0].update(coil_r_ohm="30"), "coils[0].coil_r_ohm"),
    (lambda d: d["coils"][0].update(gain=1.0), "coils[0].gain"),
    (lambda d: d.setdefault("field", {}).update(model="magpy"), "field.model"),
    (lambda d: d.setdefault("field", {}).update(coil_radius_m=0.01), "field.coil_radius_m"),
    (lambda d: d.setdefault("field", {}).update(coil_inner_radius_m=0.02), "field.coil_inner_radius_m"),
    (lambda d: d["fluid"].update(drag_scale=-1.0), "fluid.drag_scale"),
    (lambda d: d.setdefault("camera", {}).update(drop_prob=1.5), "camera.drop_prob"),
])
def test_bad_plant_keys_are_named(edit, key):
    data = load_file(SCENARIO_DIR / "2d.toml")
    edit(data)
    with pytest.raises(ConfigError, match=key.replace("[", r"\[").replace("]", r"\]")):
        from_dict(data, where="x.toml")


def test_finite_field_too_close_to_a_coil_is_refused():
    data = load_file(SCENARIO_DIR / "2d.toml")
    data["field"] = {"model": "finite", "coil_outer_radius_m": 0.05, "coil_length_m": 0.12}
    with pytest.raises(ConfigError, match="field.model"):
        from_dict(data, where="x.toml")


def test_scenario_round_trips_through_its_dict():
    s = load_scenario("transport").with_overrides(coil_k_scale=[0.9, 1.1], coil_r_ohm_by_coil=[33.0, np.nan],
                                                  field_model__model="finite", fluid__drag_scale=1.3,
                                                  camera__drop_prob=0.05)
    t = from_dict(s.to_dict())
    for key in ("coil_k_scale", "coil_r_each_ohm", "coil_l_each_h", "field_coef", "coil_centers_m"):
        np.testing.assert_allclose(getattr(t, key), getattr(s, key))
    assert t.fluid == s.fluid and t.camera == s.camera and t.field_model == s.field_model
    assert t.episode == s.episode and t.net_weight_n == pytest.approx(s.net_weight_n)


def test_multipole_series_matches_the_solenoid_and_the_dipole_is_off():
    shape = coil_field.CoilShape()
    far = np.array([[0.0, 0.3, 0.4], [0.5, 0.0, 0.0]])
    np.testing.assert_allclose(coil_field.solenoid_field(far, np.zeros(3), np.array([0, 0, 1.0]), shape),
                               field.field_per_amp(far, np.zeros((1, 3)), np.array([[0, 0, 1.0]]))[:, 0],
                               rtol=3e-3, atol=1e-6)
    for name, tol in (("2d", 0.004), ("3d", 0.003)):
        s = load_scenario(name).with_overrides(field_model__model="finite")
        pos = _points(s, 30, seed=2)
        for i in range(s.n_coils):
            exact = coil_field.solenoid_field(pos, s.coil_centers_m[i], s.coil_axes[i], shape, 16, 24)
            one = slice(i, i + 1)
            series = field.field_per_amp(pos, s.coil_centers_m[one], s.coil_axes[one], s.field_coef[one])[:, 0]
            dipole = field.field_per_amp(pos, s.coil_centers_m[i:i + 1], s.coil_axes[i:i + 1])[:, 0]
            err = np.linalg.norm(series - exact, axis=1) / np.linalg.norm(exact, axis=1)
            dip = np.linalg.norm(dipole - exact, axis=1) / np.linalg.norm(exact, axis=1)
            assert err.max() < tol
            assert np.median(dip) > 0.03  # the point dipole is several % off this close


def test_finite_force_kernel_matches_energy_gradient():
    s = load_scenario("3d").with_overrides(field_model__model="finite", coil_k_scale=[0.9, 1.0, 1.1, 1.0, 0.95])
    pos = _points(s, 10, seed=4)
    cur = np.random.default_rng(1).uniform(-2, 2, (10, s.n_coils))
    force = field.magnetic_force(pos, cur, s)
    fd = np.zeros_like(force)
    for j in range(s.dim):
        e = np.zeros(s.dim)
        e[j] = 1e-6
        fd[:, j] = -(field.potential_energy(pos + e, cur, s) - field.potential_energy(pos - e, cur, s)) / 2e-6
    assert (np.linalg.norm(force - fd, axis=1) / np.linalg.norm(fd, axis=1)).max() < 1e-6
    jac = field.force_current_jacobian(pos, cur, s)
    e = np.zeros(s.n_coils)
    e[2] = 1e-6
    fd_i = (field.magnetic_force(pos, cur + e, s) - field.magnetic_force(pos, cur - e, s)) / 2e-6
    np.testing.assert_allclose(jac[:, :, 2], fd_i, rtol=1e-5, atol=1e-7 * np.abs(fd_i).max())


def test_3d_hold_is_the_minimum_power_one_on_the_preferred_signs():
    s = load_scenario("3d")
    cur, resid = field.hold_currents(s.workspace_center_m[None], s)
    assert resid[0] < 1e-9
    assert cur[0, 0] == pytest.approx(0.282, abs=0.005) and np.abs(cur[0, 1:]).max() < 1e-6
    outer, r2 = field.hold_currents(s.workspace_center_m[None], s, starts=[s.polarity * 0.5], use_polarity=False,
                                    descend=False)
    assert r2[0] < 1e-9 and np.sum(outer**2) > 10 * np.sum(cur**2)
    pts = _points(s, 12, seed=3)
    cur, resid = field.hold_currents(pts, s)
    assert resid.max() < 1e-6
    assert np.all(cur * s.polarity >= -1e-12)


def test_camera_drops_and_outliers():
    s = load_scenario("2d").with_overrides(camera__drop_prob=0.2, camera__outlier_prob=0.1, camera__noise_m=0.0)
    n = 2000
    cam = CameraModel(s, n, seed=0)
    true = np.tile(s.workspace_center_m, (n, 1))
    cam.reset(None, true)
    _, _, new = cam.observe(true, 0.01)
    assert abs(1.0 - new.mean() - 0.2) < 0.03
    meas = cam.pos_m[new]
    off = np.linalg.norm(meas - s.workspace_center_m, axis=1) > 1e-9
    assert abs(off.mean() - 0.1) < 0.03
    assert np.all((meas >= s.workspace_lo_m) & (meas <= s.workspace_hi_m))


def test_batch_env_runs_the_finite_field_with_randomization():
    s = load_scenario("2d").with_overrides(field_model__model="finite", coil_k_scale=[0.9, 1.1])
    sim = BatchSim(s, 16, seed=0, randomize={"k": 0.1, "mass": 0.1, "coil_r": 0.1, "coil_l": 0.1, "drag": 0.2})
    sim.reset()
    hold = sim.prev_action.copy()
    obs = np.full((16, sim.obs_dim), np.nan)
    for _ in range(5):
        obs, rew, term, trunc = sim.step(hold)
    assert np.isfinite(obs).all() and obs.shape == (16, sim.obs_dim)
    assert sim.physics.amp_per_duty.shape == (2, 16)


def test_area_weight_keepout_and_feasibility():
    from pentabot.sim import area

    s = load_scenario("2d")
    paper = area.weighted(s, "paper")
    assert paper.net_weight_n == pytest.approx(s.total_mass_kg * 9.81)
    assert area.weighted(s, "net").net_weight_n == pytest.approx(s.net_weight_n) and s.net_weight_n < paper.net_weight_n
    with pytest.raises(Exception, match="weight"):
        area.weighted(s, "heavy")
    # the coil body (30 mm x 40 mm winding) reaches 20 mm along the axis: beyond the 20 mm keep-out radius
    c, n = s.coil_centers_m[0], s.coil_axes[0]
    along = c + n * (0.02 + 0.5 * s.ball_radius_m)
    side = c + np.array([-n[1], n[0]]) * (0.025 + s.ball_radius_m)
    mask = area.keepout_mask(np.array([along, side, s.workspace_center_m]), s)
    assert mask.tolist() == [True, False, False]
    ok = area.feasible_points(np.array([s.workspace_center_m, [0.0, -0.13]]), s)
    assert ok.tolist() == [True, False]  # 130 mm below the coils: beyond 2 A


def test_scenario_saves_to_a_file_every_command_loads(tmp_path):
    s = load_scenario("3d").with_overrides(coil_k_scale=[1.0, 0.92, 1.05, 1.0, 1.1], coil_l_h_by_coil=[0.04] * 5,
                                           camera__latency_frames=2)
    path = s.save(tmp_path / "rig.toml", header="identified from log.csv\nby a test")
    assert path.read_text().startswith("# identified from log.csv\n# by a test\n")
    t = load_scenario(str(path))
    np.testing.assert_allclose(t.coil_k_scale, s.coil_k_scale)
    np.testing.assert_allclose(t.coil_l_each_h, 0.04)
    assert t.camera.latency_frames == 2 and t.field_model == s.field_model
