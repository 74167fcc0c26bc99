"""Where the repository's non-Python sources are: the firmware C++, protocol/spec.yaml, golden
frames, and the build folder. From a source checkout they sit beside the `pentabot` package;
an installed wheel has none of them, so commands that build C++ say so in one line."""

from __future__ import annotations

import os
from pathlib import Path

from pentabot.errors import PentabotError

PACKAGE_DIR = Path(__file__).resolve().parent
ENV_VAR = "PENTABOT_SOURCE_DIR"


def _is_checkout(root: Path) -> bool:
    return (root / "firmware" / "Makefile").is_file() and (root / "protocol" / "spec.yaml").is_file()


def checkout_root() -> Path | None:
    """The source checkout: $PENTABOT_SOURCE_DIR if set, else the folder holding this package
    when it is a checkout (editable install or running from a clone); None for a wheel."""
    env = os.environ.get(ENV_VAR)
    if env:
        return Path(env).resolve() if _is_checkout(Path(env)) else None
    root = PACKAGE_DIR.parent
    return root if _is_checkout(root) else None


def require_checkout(what: str) -> Path:
    """The checkout root, or a PentabotError saying what needs it and how to get one."""
    root = checkout_root()
    if root is None:
        where = (
            f"{ENV_VAR}={os.environ[ENV_VAR]} is not a pentabot checkout"
            if os.environ.get(ENV_VAR)
            else "this is an installed package without them"
        )
        raise PentabotError(f"{what} needs the firmware sources of a pentabot checkout ({where}): "
                            f"run from a git clone (pip install -e .) or set {ENV_VAR} to one")
    return root


def build_dir() -> Path:
    """Where C/C++ builds go: $PENTABOT_BUILD, else <checkout>/build, else a user cache folder."""
    env = os.environ.get("PENTABOT_BUILD")
    if env:
        return Path(env)
    root = checkout_root()
    if root is not None:
        return root / "build"
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "pentabot" / "build"
