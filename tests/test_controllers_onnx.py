"""OnnxPolicy: runs an exported policy on the observation, applies the remapping its metadata
asks for, and refuses a policy of another rig, observation layout, coil count or period.
The policies are tiny graphs built here with the onnx helper API (obs -> tanh(obs W))."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

from pentabot.errors import PentabotError
from pentabot.sim.closed_loop import run_bench
from pentabot.model.controller import ControlInput
from pentabot.model.controllers.factory import make_controller
from pentabot.model.controllers.onnx_policy import OnnxPolicy
from pentabot.model.observation import SUPPORTED_VERSIONS, ObservationBuilder
from pentabot.model.remap import remap_weight
from pentabot.model.scenario import load_scenario


def make_policy(path: Path, scn, weight: np.ndarray | None = None, **meta: str) -> np.ndarray:
    """Write obs -> tanh(obs @ W) with pentabot metadata (overridable by keyword); return W."""
    version = int(meta.get("obs_layout_version", 1))
    obs_dim = ObservationBuilder(scn, version=version if version in SUPPORTED_VERSIONS else 1).obs_dim
    w = weight if weight is not None else np.random.default_rng(0).normal(0, 0.3, (obs_dim, scn.n_coils))
    w = w.astype(np.float32)
    graph = helper.make_graph(
        [helper.make_node("MatMul", ["obs", "W"], ["z"]), helper.make_node("Tanh", ["z"], ["action"])],
        "tiny_policy",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", w.shape[0]])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", w.shape[1]])],
        [numpy_helper.from_array(w, "W")],
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    props = {
        "pentabot.scenario": scn.name,
        "pentabot.obs_layout_version": "1",
        "pentabot.control_period_s": str(scn.control_period_s),
        "pentabot.remap": "0",
        "pentabot.n_coils": str(scn.n_coils),
    }
    props.update({f"pentabot.{k}": v for k, v in meta.items()})
    props = {k: v for k, v in props.items() if v is not None}
    helper.set_model_props(model, props)
    onnx.save(model, str(path))
    return w


def _input(scenario, rng):
    pos = scenario.workspace_center_m + rng.uniform(-0.5, 0.5, scenario.dim) * scenario.workspace_half_m
    obs = rng.normal(size=ObservationBuilder(scenario).obs_dim).astype(np.float32)
    return ControlInput(pos, np.zeros(scenario.dim), scenario.workspace_center_m.copy(), 0.0, obs)


@pytest.mark.parametrize("remap", ["0", "1"])
def test_policy_output_is_the_graph_output_remapped_if_trained_so(tmp_path, remap):
    s = load_scenario("2d")
    w = make_policy(tmp_path / "p.onnx", s, remap=remap)
    pol = make_controller(str(tmp_path / "p.onnx"), s)
    assert isinstance(pol, OnnxPolicy) and pol.remap == (remap == "1")
    inp = _input(s, np.random.default_rng(1))
    raw = np.tanh(inp.obs.astype(np.float64) @ w)
    want = raw * remap_weight(inp.pos_m[None], s)[0] if remap == "1" else raw
    np.testing.assert_allclose(pol.act(inp), want, atol=1e-5)
    # The observation's previous action is the policy's own output, before remapping.
    np.testing.assert_allclose(pol.last_action, raw, atol=1e-5)


def test_policy_of_another_rig_is_refused_naming_both(tmp_path):
    make_policy(tmp_path / "p3.onnx", load_scenario("3d"))
    with pytest.raises(PentabotError, match=r"'3d'.*'2d'"):
        OnnxPolicy(tmp_path / "p3.onnx", load_scenario("2d"))
    # The label decides, not the graph's shape: a 2D-shaped graph labelled '3d' is refused too.
    s2 = load_scenario("2d")
    make_policy(tmp_path / "p2.onnx", s2, scenario="3d")
    with pytest.raises(PentabotError, match=r"'3d'.*'2d'"):
        OnnxPolicy(tmp_path / "p2.onnx", s2)


def test_a_2d_policy_runs_the_transport_rig(tmp_path):
    # The payload changes the load, not the rig: the paper's transport used the 2D policy.
    make_policy(tmp_path / "p.onnx", load_scenario("2d"))
    pol = OnnxPolicy(tmp_path / "p.onnx", load_scenario("transport"))
    assert pol.trained_scenario == "2d"


def test_unknown_obs_layout_version_is_refused_naming_both(tmp_path):
    s = load_scenario("2d")
    newer = max(SUPPORTED_VERSIONS) + 1
    make_policy(tmp_path / "p.onnx", s, obs_layout_version=str(newer))
    listed = ", ".join(map(str, SUPPORTED_VERSIONS))
    with pytest.raises(PentabotError, match=rf"version {newer}.*versions {listed}: use a newer pentabot"):
        OnnxPolicy(tmp_path / "p.onnx", s)


@pytest.mark.parametrize("version", SUPPORTED_VERSIONS)
def test_every_supported_layout_runs_from_the_version_1_observation(tmp_path, version):
    # The bench and the host hand over the version-1 observation; a version-2 policy extends it
    # itself, exactly as the training env's version-2 builder does.
    s = load_scenario("2d")
    w = make_policy(tmp_path / "p.onnx", s, obs_layout_version=str(version))
    pol = OnnxPolicy(tmp_path / "p.onnx", s)
    assert pol.obs_dim == ObservationBuilder(s, version=version).obs_dim
    base, own = ObservationBuilder(s), ObservationBuilder(s, version=version)
    base.reset(1)
    own.reset(1)
    pol.reset()
    rng = np.random.default_rng(3)
    for k in range(20):
        pos = s.workspace_center_m + rng.uniform(-0.5, 0.5, (1, 2)) * s.workspace_half_m
        args = (pos, rng.normal(0, 0.05, (1, 2)), k * 0.01, rng.uniform(-1, 1, (1, 2)), s.workspace_center_m[None])
        inp = ControlInput(pos[0], np.zeros(2), s.workspace_center_m.copy(), k * 0.01, base.push(*args)[0])
        got = pol.act(inp)
        np.testing.assert_allclose(got, np.tanh(own.push(*args) @ w)[0], atol=1e-5)


@pytest.mark.parametrize(
    "meta, message",
    [
        ({"n_coils": "5"}, "drives 5 coils"),
        ({"control_period_s": "0.02"}, "control period of 0.02"),
        ({"remap": "yes"}, "pentabot.remap"),
        ({"scenario": None}, "lacks metadata pentabot.scenario"),
        ({"estimator": "kalman"}, "pentabot.estimator must be one of tracker, raw"),
    ],
)
def test_inconsistent_metadata_is_refused(tmp_path, meta, message):
    s = load_scenario("2d")
    make_policy(tmp_path / "p.onnx", s, **meta)
    with pytest.raises(PentabotError, match=message):
        OnnxPolicy(tmp_path / "p.onnx", s)


def test_not_an_onnx_file_is_a_clear_error(tmp_path):
    bad = tmp_path / "junk.onnx"
    bad.write_bytes(b"not a model")
    with pytest.raises(PentabotError, match="not a readable ONNX model"):
        OnnxPolicy(bad, load_scenario("2d"))


def test_policy_runs_on_the_bench(tmp_path):
    s = load_scenario("2d")
    make_policy(tmp_path / "p.onnx", s, weight=np.zeros((ObservationBuilder(s).obs_dim, s.n_coils)))
    res = run_bench(s, str(tmp_path / "p.onnx"), switches=1, dwell_s=0.3)
    # An all-zero policy leaves the coils off: the ball drops, the bench still completes.
    assert res.controller == "onnx:p.onnx"
    assert np.all(res.duty == 0.0)
    assert res.pos_m[-1, -1] < res.pos_m[0, -1]


@pytest.mark.parametrize("name", ["2d", "3d"])
def test_per_position_remap_weights_equal_the_batch_ones(name):
    from pentabot.model.remap import RemapWeights

    s = load_scenario(name)
    rng = np.random.default_rng(3)
    pos = s.workspace_center_m + rng.uniform(-1, 1, (20, s.dim)) * s.workspace_half_m
    fast = RemapWeights(s)
    got = np.array([fast.weights(p, np.empty(s.n_coils)).copy() for p in pos])
    np.testing.assert_array_equal(got, remap_weight(pos, s))   # the same floats: the squares in axis order
    assert got.min() < 1.0  # some positions near a coil: the weight is not the trivial 1


@pytest.mark.parametrize("policy", ["pentabot2d_ppo.onnx", "pentabot2d_robust.onnx", "pentabot3d_robust.onnx",
                                    "pentabot3d_ppo.onnx", "pentabot3d_adaptive.onnx", "pentabot2d_smooth.onnx"])
def test_act_equals_the_plain_computation(policy):
    """act()'s fast path (bound buffers, the session's own run, plain floats) returns what the
    plain computation does: session.run on the policy's observation, clipped, remapped, the
    load gain applied (a second LoadAdapter fed the same), over a run of steps."""
    import onnxruntime as ort

    from pentabot.model.controllers.load_adapt import LoadAdapter
    from pentabot.model.observation import PolicyObservation
    from pentabot.policies import find_shipped

    path = find_shipped(policy)
    if path is None:
        pytest.skip(f"{policy} is not shipped")
    s = load_scenario("2d" if "2d" in policy else "3d")
    pol = OnnxPolicy(path, s)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    pobs = PolicyObservation(s, pol.obs_version)
    adapter = LoadAdapter(pol.adapter.settings, s.control_period_s)
    pol.reset()
    rng = np.random.default_rng(5)
    for _ in range(30):
        inp = _input(s, rng)
        got = pol.act(inp)
        raw = np.asarray(sess.run(["action"], {"obs": pobs(inp.obs)})[0])[0]
        want = np.clip(raw, -1.0, 1.0).astype(float)
        np.testing.assert_array_equal(pol.last_action, np.clip(raw, -1.0, 1.0))
        if pol.remap:
            want = want * remap_weight(inp.pos_m[None], s)[0]
        if adapter.settings.enabled:
            adapter.update(inp.target_m, inp.pos_m, inp.vel_m_s)
            want = adapter.apply(want)
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7)


def test_the_recorded_estimator_feeds_the_policy_on_the_bench(tmp_path):
    """A policy is fed by the estimator its metadata names (pentabot.estimator), whatever the
    scenario's camera.tracker says; one without the key follows the scenario (the tracker by default)."""
    s = load_scenario("2d").with_overrides(camera__noise_m=1e-3)
    duty = {}
    for kind in (None, "tracker", "raw"):
        path = tmp_path / f"p_{kind}.onnx"
        weight = np.random.default_rng(0).normal(0, 0.3, (ObservationBuilder(s).obs_dim, 2))
        if kind is None:
            make_policy(path, s, weight=weight)
        else:
            make_policy(path, s, weight=weight, estimator=kind)
        assert OnnxPolicy(path, s).trained_estimator == kind
        duty[kind] = run_bench(s, str(path), switches=1, dwell_s=0.2).duty
    np.testing.assert_array_equal(duty[None], duty["tracker"])
    assert not np.array_equal(duty["raw"], duty["tracker"])
    raw_scn = s.with_overrides(camera__tracker=False)
    np.testing.assert_array_equal(run_bench(raw_scn, str(tmp_path / "p_None.onnx"), switches=1, dwell_s=0.2).duty,
                                  duty["raw"])
    np.testing.assert_array_equal(run_bench(raw_scn, str(tmp_path / "p_tracker.onnx"), switches=1,
                                            dwell_s=0.2).duty, duty["tracker"])
