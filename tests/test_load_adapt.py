"""The adaptive load gain (pentabot/model/controllers/load_adapt.py) and what it is for: a
controller built on the nominal 2D rig carrying the 1 g transport payload it was never told of."""

import numpy as np
import pytest

from pentabot.model.controllers.load_adapt import LoadAdapter, LoadAdaptSettings
from pentabot.model.scenario import load_scenario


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


def test_the_batch_adapter_is_the_one_env_adapter_per_env():
    from pentabot.model.controllers.load_adapt import BatchLoadAdapter

    settings = LoadAdaptSettings.from_text("rate 50 vel 0.05 clip 0.005 min 0.5 max 3")
    rng = np.random.default_rng(4)
    n = 6
    batch = BatchLoadAdapter(settings, 0.01, n)
    ones = [LoadAdapter(settings, 0.01) for _ in range(n)]
    start = rng.uniform(0.3, 3.5, n)   # some outside [min, max]: both clip them
    batch.reset(np.arange(n), start)
    for a, s0 in zip(ones, start, strict=True):
        a.reset(float(s0))
    for _ in range(200):
        tgt, pos, vel = rng.normal(0, 0.004, (n, 2)), rng.normal(0, 0.004, (n, 2)), rng.normal(0, 0.05, (n, 2))
        duty = rng.uniform(-1, 1, (n, 2))
        batch.update(tgt, pos, vel)
        got = batch.apply(duty)
        for i, a in enumerate(ones):
            a.update(tgt[i], pos[i], vel[i])
            np.testing.assert_allclose(got[i], a.apply(duty[i]), rtol=1e-12, atol=0)
    np.testing.assert_allclose(batch.scale, [a.scale for a in ones], rtol=1e-12)


def _sim_step_duty(sim, action: np.ndarray) -> np.ndarray:
    """The duty one BatchSim step hands its physics."""
    seen: list[np.ndarray] = []
    physics = sim.physics
    orig = physics.step

    def spy(duty):
        seen.append(np.array(duty))
        return orig(duty)

    physics.step = spy
    try:
        sim.step(action)
    finally:
        physics.step = orig
    return seen[0]


def test_training_envs_with_the_load_gain_start_at_the_holding_ratio_and_scale_the_duty():
    from pentabot.sim.batch import BatchSim

    s = load_scenario("2d")
    settings = LoadAdaptSettings.from_text("rate 50 vel 0 clip 0.005 min 0.5 max 3")
    domain = {"k_range": 0.2, "mass_range": 0.2, "coil_r_range": 0.2, "corner_frac": 0.5}
    plain = BatchSim(s, 8, seed=3, domain=domain, obs_version=2)
    adapted = BatchSim(s, 8, seed=3, domain=domain, obs_version=2, load_adapt=settings)
    plain.reset()
    adapted.reset()
    gain = adapted.load_adapt
    assert gain is not None and plain.load_adapt is None
    # a plant 20 % weaker holds the ball with 25 % more current, and one with 20 % more coil resistance
    # at 20 % more duty: the gain starts at the duty ratio, as the host's handover (handover_current_a)
    r_scale = s.amp_per_duty_each[0] / adapted.physics.amp_per_duty_env(np.arange(8))[:, 0]
    assert np.ptp(r_scale) > 0.1
    np.testing.assert_allclose(gain.scale, adapted.physics.hold_scale(np.arange(8)) * r_scale, rtol=1e-9)
    assert np.ptp(gain.scale) > 0.1
    action = np.full((8, 2), 0.3, np.float32)
    want = _sim_step_duty(plain, action)
    got = _sim_step_duty(adapted, action)
    np.testing.assert_allclose(got, np.clip(want * gain.scale[:, None], -1, 1))   # the scale after this update


def test_a_policy_s_gain_starts_from_the_force_of_the_holding_currents_whatever_their_pattern():
    """3D, coils tilted 3 degrees: the bench's plant holds the ball with the four outer coils, the
    policy's rig with the central one. A ratio of the currents started the gain at its 0.5 floor
    (76 % in band, 35 wall contacts for a policy trained with the gain); their force on the
    policy's rig against the bare ball's weight starts it at ~1, and at k -20 % at 1.25."""
    from pentabot.bench.robust import Condition, plant_for
    from pentabot.model.field import hold_currents

    settings = LoadAdaptSettings.from_text("rate 50 vel 0 clip 0.005 min 0.5 max 3")
    rig = load_scenario("3d")
    pos = np.asarray(rig.workspace_center_m, float)
    own, _ = hold_currents(pos[None, :], rig)
    for cond, want in ((Condition("tilt", {"tilt_deg": 3.0}), 1.0), (Condition("weak", {"k_scale": 0.8}), 1.25)):
        held, _ = hold_currents(pos[None, :], plant_for(cond, rig, seed=0))
        by_force = LoadAdapter(settings, 0.01).handover_at(pos, held[0], rig)
        assert by_force == pytest.approx(want, rel=0.05)
        if cond.name == "tilt":
            assert LoadAdapter(settings, 0.01).handover(own[0], held[0]) == 0.5   # the pattern fooled the ratio


@pytest.mark.parametrize("r_scale", [0.8, 1.2])
def test_the_bench_hands_over_the_holding_duties_as_a_host_does(r_scale):
    """Coil R +-20 %: the same current holds the ball, at 20 % more (less) duty. The host knows
    the duties driving the coils when it takes over, not their currents (control_loop._handover),
    so the load gain must start at the duty ratio, 1.2 (0.8). Handed the plant's currents, the bench
    started it at 1 and the policies' time in band on these cells was 78-83 %, now 87-89 %."""
    from pentabot.bench.robust import Condition, plant_for
    from pentabot.model.controllers.pid import PidController
    from pentabot.sim.closed_loop import run_bench

    rig = load_scenario("2d")
    plant = plant_for(Condition("r", {"coil_r_scale": r_scale}), rig, seed=0)
    ctl = PidController(rig)
    started = []
    original = ctl.handover

    def spy(pos_m, current_a):
        original(pos_m, current_a)
        started.append(ctl.adapter.scale)

    ctl.handover = spy  # type: ignore[method-assign]
    run_bench(plant, ctl, seed=0, switches=1, dwell_s=0.05)
    assert started == [pytest.approx(r_scale, rel=1e-6)]
