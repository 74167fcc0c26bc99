"""make_controller: one name or path on the command line -> a Controller (pid, model, or an ONNX policy)."""

from __future__ import annotations

from pathlib import Path

from pentabot.config import check_input_file
from pentabot.errors import UsageError

CLASSICAL = ("pid", "model")


def make_controller(spec: str, scenario, gains_path: str | Path | None = None):
    """'pid' -> PidController, 'model' -> ModelBasedController, 'X.onnx' -> OnnxPolicy(X, scenario);
    a shipped policy may be named without folder or suffix ('pentabot2d_ppo')."""
    if spec == "pid":
        from pentabot.model.controllers.pid import PidController

        return PidController(scenario, gains_path=gains_path)
    if spec == "model":
        from pentabot.model.controllers.model_based import ModelBasedController

        return ModelBasedController(scenario, gains_path=gains_path)
    from pentabot.policies import find_shipped

    shipped = None if Path(spec).exists() else find_shipped(str(spec))
    if str(spec).endswith(".onnx") or shipped is not None or Path(spec).exists():
        path = check_input_file(shipped or Path(spec), "policy file",
                                "export one with `pentabot export RUN --out X.onnx`")
        from pentabot.model.controllers.onnx_policy import OnnxPolicy

        return OnnxPolicy(path, scenario)
    raise UsageError(
        f"unknown controller {spec!r}: use 'pid', 'model', a shipped policy's name "
        "or the path of an exported .onnx policy"
    )
