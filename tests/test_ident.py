"""System identification (pentabot.ident) on seeded synthetic rigs: logs made by the host's
control loop on hidden parameters, identified knowing only the nominal scenario."""

from __future__ import annotations

import numpy as np
import pytest

from pentabot.host.telemetry_log import TelemetryLog
from pentabot.ident.excite import ExcitationSpec, ExcitingController, hold_controller
from pentabot.ident.fit import IdentificationError, identify_dynamics
from pentabot.ident.identify import identify_log, write_outputs
from pentabot.ident.log_data import IdentData, load_ident_data
from pentabot.ident.rig import RigParams, draw_rig, dynamics_of, replace, scenario_dynamics
from pentabot.ident.study import control_check
from pentabot.ident.synthetic import make_log
from pentabot.model.controller import ControlInput
from pentabot.model.scenario import load_scenario


@pytest.fixture(scope="module")
def nominal():
    return load_scenario("2d")


@pytest.fixture(scope="module")
def rig(nominal):
    """A hidden rig from the bench's ranges, with 2 frames of latency and low camera noise."""
    return replace(draw_rig(nominal, 3), latency_frames=2, noise_m=1e-4)


@pytest.fixture(scope="module")
def excited(nominal, rig, tmp_path_factory):
    path = tmp_path_factory.mktemp("ident") / "excite.csv"
    make_log(nominal, rig, path, duration_s=16.0, seed=3)
    return path, identify_log(path, nominal)


def test_draw_rig_is_seeded_and_within_the_bench_ranges(nominal):
    a, b = draw_rig(nominal, 5), draw_rig(nominal, 5)
    assert np.array_equal(a.k_scale, b.k_scale) and a.latency_frames == b.latency_frames
    rigs = [draw_rig(nominal, s) for s in range(40)]
    k = np.array([r.k_scale for r in rigs])
    assert k.min() >= 0.8 * 0.9 - 1e-9 and k.max() <= 1.2 * 1.1 + 1e-9
    assert {r.latency_frames for r in rigs} == {0, 1, 2, 3}
    assert all(0.6 <= r.drag_scale <= 1.5 and r.noise_m <= 1e-3 for r in rigs)


def test_recovers_gains_weight_time_constants_and_latency(nominal, rig, excited):
    _, ident = excited
    est, true = ident.fit.dynamics, dynamics_of(nominal, rig)
    assert np.all(np.abs(est.gain / true.gain - 1) < 0.03), (est.gain / true.gain)
    assert abs(est.gnet_m_s2 / true.gnet_m_s2 - 1) < 0.03
    assert ident.fit.tau_identified
    assert np.all(np.abs(est.tau_s / true.tau_s - 1) < 0.10), (est.tau_s / true.tau_s)
    assert est.latency_frames == true.latency_frames
    assert abs(est.noise_m / true.noise_m - 1) < 0.2
    # the uncertainties are stated and cover the errors
    err = np.abs(est.gain / true.gain - 1)
    assert np.all(ident.fit.rel_std["gain"] > 0) and np.all(err < 5 * ident.fit.rel_std["gain"] + 0.005)


def test_scenario_file_loads_and_holds_the_identified_rig(nominal, excited, tmp_path):
    log, ident = excited
    scn_path, fig = write_outputs(ident, nominal, tmp_path / "rig.toml", log, tmp_path / "resid.png")
    loaded = load_scenario(scn_path)
    back = scenario_dynamics(loaded, nominal)
    est = ident.fit.dynamics
    assert np.allclose(back.gain, est.gain, rtol=1e-6) and np.isclose(back.gnet_m_s2, est.gnet_m_s2, rtol=1e-6)
    assert np.allclose(back.tau_s, est.tau_s, rtol=1e-6) and back.latency_frames == est.latency_frames
    assert np.isclose(back.drag_lin_1_s, est.drag_lin_1_s, rtol=1e-6)
    assert fig is not None and fig.stat().st_size > 10_000


def test_model_based_controller_from_the_identified_file_passes_as_with_the_truth(nominal, rig, excited):
    _, ident = excited
    out = control_check(nominal, rig, ident.scenario(nominal), seed=0, switches=3)
    assert out["true"][0] == 1.0
    assert out["identified"][0] >= out["true"][0]
    assert out["identified"][1] >= out["true"][1] - 0.05


def test_nominal_file_would_not_pass(nominal, rig):
    """The check above is not trivially true: with the nominal scenario the controller does clearly worse
    (less so since the baselines' integrators and load gain were sized for the bench's ranges)."""
    out = control_check(nominal, rig, nominal, seed=0, switches=3)
    assert out["identified"][1] < out["true"][1] - 0.05


def test_plain_log_without_excitation_gives_wider_uncertainty(nominal, rig, excited, tmp_path):
    path = tmp_path / "plain.csv"
    make_log(nominal, rig, path, duration_s=16.0, seed=4, excite=None, moves=6)
    plain = identify_log(path, nominal)
    assert not plain.fit.excited and any("no excitation" in w for w in plain.warnings)
    _, ident = excited
    assert np.all(plain.fit.rel_std["gain"] > ident.fit.rel_std["gain"])
    true = dynamics_of(nominal, rig)
    assert np.all(np.abs(plain.fit.dynamics.gain / true.gain - 1) < 0.10)


def test_refuses_a_short_log_with_one_reason(nominal, rig, tmp_path):
    path = tmp_path / "short.csv"
    make_log(nominal, rig, path, duration_s=3.0, seed=1)
    with pytest.raises(IdentificationError, match="too short"):
        identify_log(path, nominal)


def test_refuses_an_unexcited_log(nominal):
    n = 2000
    rng = np.random.default_rng(0)
    data = IdentData(t_s=np.arange(n) * 0.01, pos_m=nominal.workspace_center_m + rng.normal(0, 2e-4, (n, 2)),
                     valid=np.ones(n, bool), duty=np.tile([0.375, -0.375], (n, 1)), duty_source="duty",
                     excitation=None, fresh=None, meta={}, path="flat.csv")
    with pytest.raises(IdentificationError, match="unexcited"):
        identify_dynamics(nominal, data)


def test_cli_refusal_is_one_line(nominal, rig, tmp_path, capsys):
    from pentabot.cli import main

    path = tmp_path / "short.csv"
    make_log(nominal, rig, path, duration_s=2.0, seed=1)
    code = main(["identify", str(path), "--scenario", "2d", "--out", str(tmp_path / "r.toml")])
    err = capsys.readouterr().err
    assert code != 0 and "too short" in err and "Traceback" not in err


def test_log_reader_takes_both_applied_duty_layouts(tmp_path):
    from pentabot import protocol

    full = protocol.PWM_TOP
    for cols, row in ((["t_s", "pos_x_m", "pos_y_m", "fw_applied"], {"fw_applied": f"{full} -{full // 2} 0 0 0"}),
                      (["t_s", "pos_x_m", "pos_y_m", "fw_applied_0", "fw_applied_1"],
                       {"fw_applied_0": full, "fw_applied_1": -(full // 2)})):
        path = tmp_path / f"{len(cols)}.csv"
        with TelemetryLog(path, cols) as log:
            log.event("start")
            for k in range(3):
                log.row({"t_s": k * 0.01, "pos_x_m": 0.0, "pos_y_m": -0.07, **row})
        data = load_ident_data(path, 2, 2)
        assert data.duty_source == "fw_applied" and np.allclose(data.duty[0], [1.0, -(full // 2) / full])
        assert len(data.t_s) == 3


def test_excitation_stays_within_amplitude_polarity_and_pauses_off_target(nominal):
    spec = ExcitationSpec(amplitude=0.05, seed=2)
    ctl = ExcitingController(hold_controller(nominal), nominal, spec)
    centre = nominal.workspace_center_m
    exc = []
    for k in range(200):
        duty = ctl.act(ControlInput(centre, np.zeros(2), centre, k * 0.01, np.zeros(1)))
        assert duty[0] >= 0 and duty[1] <= 0  # the coils keep their polarity
        exc.append(ctl.last_excitation.copy())
    exc = np.array(exc)
    assert np.abs(exc).max() <= 0.05 + 1e-12 and np.std(exc[:, 0]) > 0.02
    far = centre + np.array([0.0, 0.018])
    ctl.act(ControlInput(far, np.zeros(2), centre, 2.0, np.zeros(1)))
    assert np.all(ctl.last_excitation == 0)
    assert set(ctl.log_values()) == set(ctl.log_columns())


def test_nominal_rig_is_the_scenario(nominal):
    d = dynamics_of(nominal, RigParams.nominal(nominal))
    assert np.isclose(d.gnet_m_s2, nominal.net_weight_n / nominal.effective_mass_kg)
    assert np.allclose(d.tau_s, nominal.coil_l_h / nominal.coil_r_ohm)



def test_automatic_amplitude_follows_the_hold_duty(nominal):
    """55 % of the duty that holds the ball at the centre, at most 0.2: 0.2 in 2D, below 0.1 in
    3D (whose centre coil alone holds with 0.14); the controller and its log use the value."""
    spec = ExcitationSpec()
    assert spec.amplitude is None and spec.resolved(nominal).amplitude == 0.2
    three = load_scenario("3d")
    amp = spec.resolved(three).amplitude
    assert amp is not None and 0.05 < amp < 0.1
    ctl = ExcitingController(hold_controller(three), three, spec)
    assert ctl.spec.amplitude == amp and ctl.spec.as_dict()["amplitude"] == amp
    assert ExcitationSpec(amplitude=0.05).resolved(three).amplitude == 0.05


def test_hold_keeps_the_ball_at_three_frames_of_latency(nominal):
    """The excitation's hold (Smith predictor over the nominal latency + 1) keeps a noisy rig
    with 3 frames of latency near the target while it excites; the former hold lost it."""
    rig = replace(draw_rig(nominal, 14), latency_frames=3, noise_m=7e-4)
    res = make_log(nominal, rig, "/dev/null", duration_s=6.0, seed=14)
    err = np.abs(res.true_pos_m - res.target_m)[100:]
    held = np.all(err < 0.3 * np.asarray(nominal.workspace_size_m) / 2, axis=1)
    assert held.mean() > 0.6, held.mean()


@pytest.mark.slow
def test_recovers_a_3d_rig_with_three_frames_of_latency(tmp_path):
    """3D: five coils' gains and the net weight within 3 %, the latency exact, from a 14 s log of
    a rig with 3 frames of latency (the former soft hold lost the ball on every such rig) and
    0.4 mm of camera noise (where the former 0.4 s windows stalled 5-25 % off)."""
    three = load_scenario("3d")
    rig = replace(draw_rig(three, 14), noise_m=4e-4)
    assert rig.latency_frames == 3
    path = tmp_path / "excite3d.csv"
    make_log(three, rig, path, duration_s=14.0, seed=14)
    ident = identify_log(path, three)
    est, true = ident.fit.dynamics, dynamics_of(three, rig)
    assert est.latency_frames == 3
    assert np.all(np.abs(est.gain / true.gain - 1) < 0.03), (est.gain / true.gain)
    assert abs(est.gnet_m_s2 / true.gnet_m_s2 - 1) < 0.03
