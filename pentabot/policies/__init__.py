"""The shipped ONNX policies and their model cards (package data): a policy can be named by
its file name alone (`--controller pentabot2d_ppo`) from any folder."""

from __future__ import annotations

from pathlib import Path

POLICY_DIR = Path(__file__).resolve().parent


def shipped_policies() -> list[Path]:
    """Every shipped .onnx policy, sorted by name."""
    return sorted(POLICY_DIR.glob("*.onnx"))


def find_shipped(name: str) -> Path | None:
    """The shipped policy called NAME or NAME.onnx (no folder part), or None."""
    if "/" in name or not name:
        return None
    path = POLICY_DIR / (name if name.endswith(".onnx") else name + ".onnx")
    return path if path.is_file() else None


def policy_metadata(path: str | Path) -> dict[str, str]:
    """An ONNX policy's metadata (its `pentabot.*` keys: period, scenario, estimator, ...)
    without preparing it to run: graph optimization off, so reading it costs little."""
    import onnxruntime as ort

    from pentabot.errors import ConfigError

    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
    try:
        session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own types for a corrupt or foreign file
        raise ConfigError(f"{path}: not a readable ONNX model: {exc}") from None
    return dict(session.get_modelmeta().custom_metadata_map)
