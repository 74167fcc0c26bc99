"""The exported graph carries no no-op nodes, and `export --policy` rewrites an older file to the same outputs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import pytest
from onnx import TensorProto, helper, numpy_helper

import pentabot
from pentabot.cli import main
from pentabot.training.export import INPUT_NAME, OUTPUT_NAME, read_metadata
from pentabot.training.onnx_lean import lean_model

POLICIES = Path(pentabot.__file__).parent / "policies"
SHIPPED = str(POLICIES / "pentabot2d_ppo.onnx")


def _ops(path_or_model) -> list[str]:
    model = onnx.load(str(path_or_model)) if not isinstance(path_or_model, onnx.ModelProto) else path_or_model
    return [n.op_type for n in model.graph.node]


def _run(path, obs: np.ndarray) -> np.ndarray:
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return np.asarray(sess.run([OUTPUT_NAME], {INPUT_NAME: obs})[0])


def _traced_like(high: float) -> onnx.ModelProto:
    """The node pattern the PPO trace leaves: Flatten, Gemm, Min(high), Max(-high), Clip(-1, 1)."""
    w = numpy_helper.from_array(np.random.default_rng(0).normal(0, 2, (2, 3)).astype(np.float32), "w")
    b = numpy_helper.from_array(np.zeros(2, np.float32), "b")
    hi = numpy_helper.from_array(np.full(2, high, np.float32), "hi")
    lo = numpy_helper.from_array(np.full(2, -high, np.float32), "lo")
    cmin = numpy_helper.from_array(np.array(-1.0, np.float32), "cmin")
    cmax = numpy_helper.from_array(np.array(1.0, np.float32), "cmax")
    nodes = [
        helper.make_node("Flatten", [INPUT_NAME], ["f"], axis=1),
        helper.make_node("Gemm", ["f", "w", "b"], ["g"], transB=1),
        helper.make_node("Min", ["g", "hi"], ["mn"]),
        helper.make_node("Max", ["mn", "lo"], ["mx"]),
        helper.make_node("Clip", ["mx", "cmin", "cmax"], [OUTPUT_NAME]),
    ]
    graph = helper.make_graph(
        nodes, "t", [helper.make_tensor_value_info(INPUT_NAME, TensorProto.FLOAT, ["batch", 3])],
        [helper.make_tensor_value_info(OUTPUT_NAME, TensorProto.FLOAT, ["batch", 2])], [w, b, hi, lo, cmin, cmax])
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])


def _old_policy_file(tmp_path) -> str:
    """A policy file as exports before the rewrite wrote it: the traced no-op nodes and the metadata."""
    model = _traced_like(1.0)
    for key, value in read_metadata(SHIPPED).items():
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    path = tmp_path / "old.onnx"
    onnx.save(model, str(path))
    return str(path)


def test_policy_rewrite_drops_the_no_op_nodes_and_keeps_outputs_and_metadata(tmp_path, capsys):
    old, out = _old_policy_file(tmp_path), tmp_path / "lean.onnx"
    assert main(["export", "--policy", old, "--out", str(out)]) == 0
    assert "removed 3 no-op node(s) (Flatten, Min, Max)" in capsys.readouterr().out
    assert _ops(out) == ["Gemm", "Clip"]
    obs = np.random.default_rng(1).normal(0, 3, (5000, 3)).astype(np.float32)
    assert np.array_equal(_run(old, obs), _run(out, obs))
    assert np.ptp(_run(out, obs)) == 2.0   # the clip is reached at both ends: the check means something
    assert read_metadata(out) == read_metadata(old)


@pytest.mark.parametrize("path", sorted(POLICIES.glob("*.onnx")), ids=lambda p: p.name)
def test_shipped_policies_carry_no_no_op_nodes(path):
    ops = _ops(path)
    assert "Flatten" not in ops and "Min" not in ops and "Max" not in ops, f"{path}: `pentabot export --policy` it"


def test_policy_rewrite_sets_or_drops_the_load_gain(tmp_path):
    out = tmp_path / "adapt.onnx"
    assert "pentabot.load_adapt" not in read_metadata(SHIPPED)
    assert main(["export", "--policy", SHIPPED, "--out", str(out), "--load-adapt", "rate 50 vel 0 clip 0.005"]) == 0
    assert read_metadata(out)["pentabot.load_adapt"].startswith("rate 50")
    assert main(["export", "--policy", str(out), "--out", str(out), "--load-adapt", "off"]) == 0
    assert "pentabot.load_adapt" not in read_metadata(out)


def test_export_needs_a_run_or_a_policy_and_not_both(tmp_path, capsys):
    assert main(["export", "--out", str(tmp_path / "x.onnx")]) == 2
    assert "one of the two" in capsys.readouterr().err
    assert main(["export", str(tmp_path), "--policy", SHIPPED, "--out", str(tmp_path / "x.onnx")]) == 2
    card = ["--card", str(tmp_path / "c.md")]
    assert main(["export", "--policy", SHIPPED, "--out", str(tmp_path / "x.onnx"), *card]) == 2
    assert "need a RUN folder" in capsys.readouterr().err


def test_clamps_within_the_clip_are_kept():
    # action bounds of +-0.5 change the output: Min/Max are not no-ops there, only the Flatten goes
    lean, removed = lean_model(_traced_like(0.5))
    assert removed == ["Flatten"] and "Min" in _ops(lean) and "Max" in _ops(lean)
    lean, removed = lean_model(_traced_like(1.0))
    assert removed == ["Flatten", "Min", "Max"] and _ops(lean) == ["Gemm", "Clip"]


def test_a_rewrite_that_changes_outputs_is_refused(monkeypatch):
    from pentabot.errors import PentabotError
    from pentabot.training import onnx_lean

    model = _traced_like(0.5)
    # pretend the +-0.5 clamps were removable: the check against the original graph must catch it
    monkeypatch.setattr(onnx_lean, "_removable", lambda m: {"mx": "g", "mn": "g", "f": INPUT_NAME})
    with pytest.raises(PentabotError, match="changed its output"):
        lean_model(model)
