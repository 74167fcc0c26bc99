"""Export a trained policy to ONNX.

Raw observation in ("obs"), coil drives out ("action"), with metadata the host checks.

The graph is the PolicyGraph (observation normalization, deterministic actor, action scaling and
clipping to [-1, 1] all inside), without the no-op nodes tracing leaves (onnx_lean). Remapping is
NOT in the graph: it needs the ball position and is applied by the controller
(pentabot.model.controllers.onnx_policy) when "pentabot.remap" is "1".

Metadata keys (model.metadata_props):
  pentabot.scenario            scenario name the policy was trained on
  pentabot.obs_layout_version  pentabot.model.observation.OBS_LAYOUT_VERSION at training time
  pentabot.obs_dim             observation width
  pentabot.control_period_s    control period the policy was trained with
  pentabot.remap               "1" if trained with action remapping, else "0"
  pentabot.n_coils             number of outputs
  pentabot.algo, pentabot.steps, pentabot.seed, pentabot.git_rev, pentabot.version, pentabot.run
  pentabot.load_adapt          optional (`export --load-adapt`): the adaptive load gain the policy runs with
  pentabot.estimator           "tracker" / "raw": what the training envs observed through (runs that recorded it)
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

from pentabot.errors import UsageError
from pentabot.protocol import PWM_TOP
from pentabot.model.controllers.onnx_policy import (  # the one file format
    ESTIMATOR_KEY,
    INPUT_NAME,
    OUTPUT_NAME,
    REQUIRED_METADATA,
)
from pentabot.training.onnx_lean import lean_model

OPSET = 17


def _set_metadata(model: Any, metadata: dict[str, str]) -> None:
    """Replace the ONNX model's metadata_props with `metadata` (every value as a string)."""
    del model.metadata_props[:]
    for key, value in metadata.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = str(key), str(value)


def export_graph(graph: Any, obs_dim: int, out_path: str | Path, metadata: dict[str, str]) -> Path:
    """Trace a PolicyGraph to ONNX (legacy exporter, opset 17, dynamic batch) and attach the metadata."""
    import onnx
    import torch

    missing = [k for k in REQUIRED_METADATA if k not in metadata]
    if missing:
        raise UsageError(f"export metadata lacks {', '.join(missing)}")
    out = Path(out_path)
    if out.suffix != ".onnx":
        raise UsageError(f"--out must end in .onnx, got {out}")
    out.parent.mkdir(parents=True, exist_ok=True)
    graph = graph.cpu().eval()
    dummy = torch.zeros(1, int(obs_dim), dtype=torch.float32)
    with torch.no_grad(), warnings.catch_warnings():
        # dynamo=False: the dynamo exporter fails on SB3 policies with torch 2.13; its deprecation notice is expected.
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            graph,
            (dummy,),
            str(out),
            input_names=[INPUT_NAME],
            output_names=[OUTPUT_NAME],
            dynamic_axes={INPUT_NAME: {0: "batch"}, OUTPUT_NAME: {0: "batch"}},
            opset_version=OPSET,
            do_constant_folding=True,
            dynamo=False,
        )
    model = onnx.load(str(out))
    _set_metadata(model, metadata)
    model.doc_string = "Maglev-Pentabot policy: raw observation -> coil drives in [-1, 1] (remap per pentabot.remap)"
    onnx.checker.check_model(model)
    model, _ = lean_model(model)   # the traced no-op nodes cost the host ~25 % of the run
    onnx.save(model, str(out))
    return out


def relean_policy(in_path: str | Path, out_path: str | Path, metadata: dict[str, str | None] | None = None
                  ) -> tuple[Path, list[str], dict[str, str]]:
    """Rewrite an exported policy file without the graph's no-op nodes (onnx_lean; exact), for files
    exported before export did it. `metadata`: keys to set (a value of None drops the key). Returns
    the written file, the op types removed and the metadata it carries."""
    import onnx

    from pentabot.config import check_input_file

    src = check_input_file(in_path, "policy file", "give a policy written by `pentabot export`")
    out = Path(out_path)
    if out.suffix != ".onnx":
        raise UsageError(f"--out must end in .onnx, got {out}")
    try:
        model = onnx.load(str(src))
    except Exception as exc:  # a truncated or foreign file: onnx raises its own types
        raise UsageError(f"{src}: not a readable ONNX model: {exc}") from None
    meta = {p.key: p.value for p in model.metadata_props}
    missing = [k for k in REQUIRED_METADATA if k not in meta]
    if missing:
        raise UsageError(f"{src} lacks metadata {', '.join(missing)}: it was not written by `pentabot export`")
    for key, value in (metadata or {}).items():
        if value is None:
            meta.pop(key, None)
        else:
            meta[key] = value
    _set_metadata(model, meta)
    model, removed = lean_model(model)
    out.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(model, str(out))
    return out, removed, meta


def read_metadata(path: str | Path) -> dict[str, str]:
    """The pentabot.* metadata of an exported policy."""
    import onnx

    model = onnx.load(str(path), load_external_data=False)
    return {p.key: p.value for p in model.metadata_props}


def load_run_model(run: Any, kind: str = "best") -> tuple[Any, Any]:
    """Load the SB3 model (and VecNormalize statistics, or None) of a run folder's best/final/latest model."""
    import pickle

    from pentabot.training.algorithms import algo_class
    from pentabot.training.hyperparams import ALGOS

    model_path = run.find_model(kind)
    algo = run.meta["algo"]
    if algo not in ALGOS:
        raise UsageError(f"{run.path}: unknown algorithm {algo!r} in meta.json")
    cls = algo_class(algo)
    try:
        model = cls.load(str(model_path), device="cpu")
    except Exception as exc:  # a corrupt or foreign zip: say which file
        raise UsageError(f"cannot load {model_path}: {exc}") from None
    vecnorm = None
    stats = model_path.parent / "vecnormalize.pkl"
    if stats.is_file():
        with open(stats, "rb") as f:
            vecnorm = pickle.load(f)
    return model, vecnorm


def run_metadata(run: Any, model: Any, kind: str) -> dict[str, str]:
    """The ONNX metadata of a run's model, from its meta.json."""
    from pentabot import __version__

    meta = run.meta
    return {
        "pentabot.scenario": str(meta["scenario"]),
        "pentabot.obs_layout_version": str(meta["obs_layout_version"]),
        "pentabot.obs_dim": str(meta.get("obs_dim", int(np.prod(model.observation_space.shape)))),
        "pentabot.control_period_s": repr(float(meta["control_period_s"])),
        "pentabot.remap": "1" if meta.get("remap", True) else "0",
        "pentabot.n_coils": str(int(np.prod(model.action_space.shape))),
        "pentabot.algo": str(meta["algo"]),
        "pentabot.steps": str(int(model.num_timesteps)),
        "pentabot.seed": str(meta.get("seed", "")),
        "pentabot.git_rev": str(meta.get("git_rev", "unknown")),
        "pentabot.version": __version__,
        "pentabot.run": f"{run.path.name}/{kind}",
        # runs made before meta.json recorded it get no key: their policies follow the scenario's
        # camera.tracker, as every policy did before (their shipped matrices were measured that way)
        **({ESTIMATOR_KEY: str(meta["estimator"])} if "estimator" in meta else {}),
    }


def export_run(run_path: str | Path, out_path: str | Path, kind: str = "best",
               extra_metadata: dict[str, str] | None = None) -> tuple[Path, dict[str, str]]:
    """Export a run folder's best (or final / latest) model to ONNX; returns the file and its metadata
    (`extra_metadata`: more keys, e.g. the adaptive load gain the policy runs with)."""
    from pentabot.training.policy_graph import build_policy_graph
    from pentabot.training.run_folder import open_run

    run = open_run(run_path)
    model, vecnorm = load_run_model(run, kind)
    graph = build_policy_graph(model, vecnorm)
    meta = {**run_metadata(run, model, kind), **(extra_metadata or {})}
    obs_dim = int(np.prod(model.observation_space.shape))
    return export_graph(graph, obs_dim, out_path, meta), meta


# The export gate: torch and onnxruntime may differ by this much (in action units, full drive = 1). One PWM count
# is 1/PWM_TOP = 5e-4 of full drive, so a tenth of a count can never change what a coil is driven with; a float32
# graph with batch renormalization (CrossQ) re-associates to ~2e-5, while a wrong weight or layer shows as >= 1e-2.
PARITY_TOL = 0.1 / PWM_TOP


def max_parity_error(graph: Any, onnx_path: str | Path, obs: np.ndarray) -> float:
    """Max |torch - onnxruntime| over a batch of observations (float32 [n, obs_dim])."""
    import onnxruntime as ort
    import torch

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    sess = ort.InferenceSession(str(onnx_path), opts, providers=["CPUExecutionProvider"])
    obs = np.ascontiguousarray(obs, dtype=np.float32)
    (got,) = sess.run([OUTPUT_NAME], {INPUT_NAME: obs})
    with torch.no_grad():
        want = graph(torch.as_tensor(obs)).numpy()
    return float(np.max(np.abs(got - want)))
