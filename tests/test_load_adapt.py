"""The adaptive load gain (pentabot/model/controllers/load_adapt.py) and what it is for: a
controller built on the nominal 2D rig carrying the 1 g transport payload it was never told of."""

import numpy as np
import pytest

from pentabot.model.controllers.load_adapt import LoadAdapter, LoadAdaptSettings


def test_settings_text_round_trip_and_bad_text():
    s = LoadAdaptSettings(200.0, 0.05, 0.01, 0.5, 3.0)
    assert LoadAdaptSettings.from_text(s.to_text()) == s
    with pytest.raises(ValueError, match="expected"):
        LoadAdaptSettings.from_text("rate 200 speed 3")
    with pytest.raises(ValueError, match="min <= 1 <= max"):
        LoadAdaptSettings.from_text("rate 200 vel 0 clip 0.01 min 1.5 max 3")


def test_scale_rises_when_the_ball_sags_falls_when_it_rides_high_and_stays_in_range():
    a = LoadAdapter(LoadAdaptSettings(100.0, 0.0, 0.01, 0.5, 3.0), 0.01)
    tgt, vel = np.array([0.0, -0.07]), np.zeros(2)
    for _ in range(10):
        a.update(tgt, tgt - [0.0, 0.005], vel)  # 5 mm below: +100 * 0.005 * 0.01 per step
    assert a.scale == pytest.approx(1.05)
    for _ in range(1000):
        a.update(tgt, tgt - [0.0, 0.5], vel)  # far below: the error clip, then the scale cap
    assert a.scale == 3.0
    for _ in range(5000):
        a.update(tgt, tgt + [0.0, 0.02], vel)
    assert a.scale == 0.5
    assert np.allclose(a.apply(np.array([0.4, -3.0])), [0.2, -1.0])  # scaled, then clipped to the duty range


def test_falling_ball_raises_the_scale_before_it_sags():
    a = LoadAdapter(LoadAdaptSettings(100.0, 0.05, 0.01, 0.5, 3.0), 0.01)
    a.update(np.zeros(2), np.zeros(2), np.array([0.0, -0.1]))
    assert a.scale == pytest.approx(1.0 + 100 * 0.005 * 0.01)


def test_handover_maps_the_model_currents_onto_the_holding_ones():
    a = LoadAdapter(LoadAdaptSettings(100.0), 0.01)
    assert a.handover(np.array([0.75, -0.75]), np.array([1.5, -1.5])) == pytest.approx(2.0)
    assert a.handover(np.array([0.75, -0.75]), np.zeros(2)) == 1.0  # coils off: nothing to learn from
    off = LoadAdapter(LoadAdaptSettings(0.0), 0.01)
    assert off.handover(np.array([0.75, -0.75]), np.array([1.5, -1.5])) == 1.0  # off: changes nothing
    assert off.update(np.zeros(2), -np.ones(2), np.zeros(2)) == 1.0


def _transport(gains_path, handover):
    from pentabot.model.controllers.pid import PidController
    from pentabot.model.scenario import load_scenario
    from pentabot.sim.closed_loop import run_bench

    ctl = PidController(load_scenario("2d"), gains_path=gains_path)  # the nominal model: no payload
    return run_bench(load_scenario("transport"), ctl, seed=0, path_laps=0.5, handover=handover)


def test_pid_on_the_nominal_model_carries_the_unseen_payload_only_with_the_load_gain(tmp_path):
    from pentabot.model.controllers.gains import GAINS_PATH

    res = _transport(None, handover=True)  # it takes over the loaded ball; the payload it is never told
    assert res.metrics.time_in_band > 0.9 and not res.contact.any()
    off = tmp_path / "gains.toml"
    text = GAINS_PATH.read_text()
    assert "adapt_rate_1_m_s = 50.0" in text
    off.write_text(text.replace("adapt_rate_1_m_s = 50.0", "adapt_rate_1_m_s = 0.0"))
    dropped = _transport(off, handover=True)  # the same without the load gain: the integrators cannot carry it
    assert dropped.metrics.time_in_band < 0.1 and dropped.contact.mean() > 0.5


def test_a_policy_run_on_the_transport_scenario_takes_the_payload_from_the_holding_currents():
    """`bench control --scenario transport --controller pentabot2d_robust`: the policy is built on
    the transport scenario, but its duties are what it learned for the bare ball; its load gain
    must start at the payload's share of the hold (it started at 1 and the ball fell: 0.1 % in
    band, 2,386 wall contacts), as it does when built on the nominal rig (the robustness bench)."""
    from pentabot.model.controllers.factory import make_controller
    from pentabot.model.field import hold_currents
    from pentabot.model.scenario import load_scenario
    from pentabot.policies import find_shipped

    transport, bare = load_scenario("transport"), load_scenario("2d")
    pos = np.asarray(transport.workspace_center_m, float)
    held, _ = hold_currents(pos[None, :], transport)
    scales = []
    for scn in (transport, bare):
        policy = make_controller(str(find_shipped("pentabot2d_robust.onnx")), scn)
        policy.handover(pos, held[0])
        scales.append(policy.adapter.scale)
    assert scales[0] == pytest.approx(scales[1]) and scales[0] > 1.5   # ~ the weight ratio, 1.97 in oil
