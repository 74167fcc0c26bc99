"""Shared pytest fixtures: building the C/C++ targets the tests need, once per session."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BUILD = ROOT / "build"


def make(target: str) -> None:
    """Run `make -C firmware TARGET` (incremental); fail the test with make's output on error."""
    proc = subprocess.run(
        ["make", "-C", str(ROOT / "firmware"), f"BUILD={BUILD}", target],
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0:
        pytest.fail(f"make {target} failed:\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}")


@pytest.fixture(scope="session")
def build_target():
    """Call `build_target("native")` to build a firmware make target; returns the build dir."""
    done: set[str] = set()

    def _build(target: str) -> Path:
        if target not in done:
            make(target)
            done.add(target)
        return BUILD

    return _build


def need_tool(name: str) -> str:
    """Return the path of a required system tool or fail with what to install."""
    path = shutil.which(name)
    if path is None:
        pytest.fail(f"{name} not found: run `make system-deps` (installs the Debian packages)")
    return path
