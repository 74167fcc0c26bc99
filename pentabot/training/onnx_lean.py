"""Fewer kernels for the same function: an exported policy graph without the no-op nodes tracing leaves.

onnxruntime's cost for a network this small (two 64-wide layers) is its per-kernel dispatch, not
the arithmetic: every node the host runs each control period is ~1-3 µs. Tracing the PolicyGraph
leaves nodes that compute nothing for the shapes and bounds a policy has:

- `Flatten(axis=1)` of the SB3 features extractor on the [batch, obs_dim] observation (already flat);
- the PPO branch's `Min(a, action_high)` then `Max(., action_low)` before the final
  `Clip(., -1, 1)`: with action_high >= 1 and action_low <= -1 (the [-1, 1] action space every
  pentabot policy has) the Clip alone gives the same values.

Both removals are exact (the same float32 bits); `lean_model` checks that on a batch of
observations with onnxruntime and refuses a rewrite that changes any output. The SAC branch's
rescale (low + (tanh + 1) / 2 (high - low)) is kept: dropping it for [-1, 1] would move outputs
by an ulp.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pentabot.errors import PentabotError
from pentabot.model.controllers.onnx_policy import INPUT_NAME, OUTPUT_NAME


def _constants(model: Any) -> dict[str, np.ndarray]:
    """Every initializer and Constant node output of the graph, by name."""
    from onnx import numpy_helper

    out = {i.name: numpy_helper.to_array(i) for i in model.graph.initializer}
    for node in model.graph.node:
        if node.op_type == "Constant" and node.attribute:
            attr = node.attribute[0]
            if attr.name == "value":
                out[node.output[0]] = numpy_helper.to_array(attr.t)
    return out


def _ranks(model: Any) -> dict[str, int]:
    """The rank of every tensor whose shape onnx's inference knows, by name."""
    from onnx import shape_inference

    graph = shape_inference.infer_shapes(model).graph
    return {v.name: len(v.type.tensor_type.shape.dim) for v in [*graph.input, *graph.value_info, *graph.output]
            if v.type.tensor_type.HasField("shape")}


def _consumers(model: Any, name: str) -> list[Any]:
    return [n for n in model.graph.node if name in n.input] + (
        [None] if any(o.name == name for o in model.graph.output) else []
    )


def _flatten_renames(model: Any) -> dict[str, str]:
    """A Flatten(axis=1) of a tensor that is already rank 2 passes it through."""
    ranks = _ranks(model)
    out = {}
    for node in model.graph.node:
        axis = next((a.i for a in node.attribute if a.name == "axis"), 1)
        if node.op_type == "Flatten" and ranks.get(node.input[0]) == 2 and axis == 1:
            out[node.output[0]] = node.input[0]
    return out


def _only_consumer(model: Any, name: str, op_type: str) -> Any | None:
    """The one node that reads tensor `name`, if it is of `op_type` and `name` is no graph output."""
    after = _consumers(model, name)
    return after[0] if len(after) == 1 and after[0] is not None and after[0].op_type == op_type else None


def _clamp_renames(model: Any) -> dict[str, str]:
    """Min(x, high) -> Max(., low) -> Clip(., lo, hi) with constant high >= hi and low <= lo: the Clip
    alone gives the same values, so it reads x."""
    consts = _constants(model)
    out = {}
    for node in model.graph.node:
        if node.op_type != "Min" or len(node.input) != 2 or node.input[1] not in consts:
            continue
        mx = _only_consumer(model, node.output[0], "Max")
        if mx is None or len(mx.input) != 2 or mx.input[0] != node.output[0] or mx.input[1] not in consts:
            continue
        clip = _only_consumer(model, mx.output[0], "Clip")
        if clip is None or len(clip.input) != 3 or clip.input[1] not in consts or clip.input[2] not in consts:
            continue
        lo, hi = float(consts[clip.input[1]]), float(consts[clip.input[2]])
        if np.all(consts[node.input[1]] >= hi) and np.all(consts[mx.input[1]] <= lo):
            out[mx.output[0]] = node.input[0]   # the Clip reads the Min's input: both go
            out[node.output[0]] = node.input[0]
    return out


def _removable(model: Any) -> dict[str, str]:
    """{output name of a removable node: the name its consumers read instead}."""
    return {**_flatten_renames(model), **_clamp_renames(model)}


def _session(model_bytes: bytes) -> Any:
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.log_severity_level = 3   # the rewrite leaves no unused initializer warnings worth showing
    return ort.InferenceSession(model_bytes, opts, providers=["CPUExecutionProvider"])


def lean_model(model: Any, check_obs: np.ndarray | None = None) -> tuple[Any, list[str]]:
    """A copy of the ONNX `model` without its no-op nodes, and the op types removed.

    `check_obs` (float32 [n, obs_dim]; default 4096 seeded normal draws at the input's width) is
    run through both graphs: any output that differs (bitwise) raises PentabotError."""
    import onnx

    rename = _removable(model)
    if not rename:
        return model, []
    lean = onnx.ModelProto()
    lean.CopyFrom(model)
    graph = lean.graph
    kept, removed = [], []
    for node in graph.node:
        if any(o in rename for o in node.output):
            removed.append(node.op_type)
            continue
        for i, name in enumerate(node.input):
            while name in rename:
                name = rename[name]
            node.input[i] = name
        kept.append(node)
    del graph.node[:]
    graph.node.extend(kept)
    used = {name for node in kept for name in node.input}
    unused = [i for i in graph.initializer if i.name not in used]
    for init in unused:
        graph.initializer.remove(init)
    onnx.checker.check_model(lean)
    if check_obs is None:
        width = graph.input[0].type.tensor_type.shape.dim[1].dim_value
        check_obs = np.random.default_rng(0).normal(0.0, 3.0, (4096, width)).astype(np.float32)
    before = _session(model.SerializeToString()).run([OUTPUT_NAME], {INPUT_NAME: check_obs})[0]
    after = _session(lean.SerializeToString()).run([OUTPUT_NAME], {INPUT_NAME: check_obs})[0]
    if before.shape != after.shape or not np.array_equal(before.view(np.uint32), after.view(np.uint32)):
        raise PentabotError("removing the graph's no-op nodes changed its output: the policy file is kept as it was")
    return lean, removed
