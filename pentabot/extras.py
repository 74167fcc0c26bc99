"""Optional dependencies (pyproject extras): import them or say in one line which extra to install.

The host's runtime install (`pip install pentabot`) has neither the training stack (`train`:
torch, stable-baselines3, onnx, tensorboard) nor matplotlib (`plot`), nor the daemon's web
stack (`daemon`: starlette, uvicorn, websockets); the commands that need
them call `require` / `pyplot` first, so a missing one is one clear line, not a traceback.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from pentabot.errors import PentabotError

TRAIN_MODULES = ("torch", "stable_baselines3", "onnx", "tensorboard")
DAEMON_MODULES = ("starlette", "uvicorn", "websockets")


class MissingExtraError(PentabotError):
    """An optional dependency is not installed; the message names the extra that brings it."""


def require(extra: str, modules: tuple[str, ...], what: str) -> None:
    """Import `modules`, or raise MissingExtraError telling to install `pentabot[extra]` for `what`."""
    missing: list[str] = []
    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError as exc:
            absent = (exc.name or name).split(".")[0]
            if absent not in modules:
                raise  # an installed module broken inside: its traceback is the useful one
            if absent not in missing:
                missing.append(absent)  # e.g. stable_baselines3 fails when torch is absent
    if missing:
        raise MissingExtraError(
            f"{what} needs {', '.join(missing)}, which this install lacks: pip install 'pentabot[{extra}]'"
        )


def pyplot(what: str) -> ModuleType:
    """matplotlib.pyplot on the file-only Agg backend, or MissingExtraError naming the `plot` extra."""
    require("plot", ("matplotlib",), what)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
