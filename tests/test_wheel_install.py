"""The wheel as a user gets it: built from this checkout, installed with only its runtime
dependencies into a fresh venv, and run from another folder (no checkout, no PYTHONPATH)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest

from pentabot.errors import EXIT_FAILED

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    """bin/ of a fresh venv holding the wheel and its runtime dependencies (no extras)."""
    tmp = tmp_path_factory.mktemp("wheel")
    # build from a copy: setuptools writes build/ and *.egg-info next to the sources it builds
    src = tmp / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(".git", ".venv", "build", "node_modules", "out", "runs",
                                                               "*.egg-info", "__pycache__", ".*cache"))
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(tmp / "dist"),
         str(src)],
        capture_output=True, text=True, env=_clean_env(),
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    (wheel,) = (tmp / "dist").glob("pentabot-*.whl")
    # no pip inside (ensurepip alone takes ~10 s): this pip installs into it, without byte-compiling the
    # dependencies (numpy, opencv, onnxruntime: ~20 s more), which Python then does on first import
    venv.create(tmp / "venv", with_pip=False)
    bin_dir = tmp / "venv" / "bin"
    proc = subprocess.run([sys.executable, "-m", "pip", "--python", str(bin_dir / "python"), "install", "-q",
                           "--no-compile", str(wheel)], capture_output=True, text=True, cwd=tmp, env=_clean_env())
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (bin_dir / "pentabot").is_file(), proc.stdout[-3000:]
    return bin_dir


def _clean_env() -> dict[str, str]:
    """This environment without what would point a fresh venv back at the checkout."""
    return {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PENTABOT_SOURCE_DIR", "VIRTUAL_ENV")}


def _run(bin_dir: Path, cwd: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(bin_dir / "pentabot"), *args], cwd=cwd, env=_clean_env(), capture_output=True, text=True,
                          timeout=300)


def test_the_wheel_runs_the_shipped_policy_from_another_folder(installed, tmp_path):
    proc = _run(installed, tmp_path, "bench", "control", "--scenario", "2d", "--controller", "pentabot2d_ppo",
                "--switches", "2")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "controller onnx:pentabot2d_ppo.onnx" in proc.stdout  # the shipped policy, not a fallback
    assert "success (reached and held 0.5 s)           2/2" in proc.stdout
    assert "no figure:" in proc.stdout and "pip install 'pentabot[plot]'" in proc.stdout  # plot is an extra
    assert (tmp_path / "out" / "bench" / "2d_pentabot2d_ppo" / "run.csv").is_file()


def test_the_wheel_has_no_training_stack_or_matplotlib(installed, tmp_path):
    code = "import importlib.util as u; print([m for m in ('torch', 'stable_baselines3', 'matplotlib') " \
           "if u.find_spec(m)])"
    proc = subprocess.run([str(installed / "python"), "-c", code], cwd=tmp_path, capture_output=True, text=True,
                          env=_clean_env())
    assert proc.stdout.strip() == "[]", proc.stdout + proc.stderr
    train = _run(installed, tmp_path, "train", "--scenario", "2d")
    assert train.returncode == EXIT_FAILED and "pip install 'pentabot[train]'" in train.stderr, train.stderr[-2000:]


def test_a_command_that_needs_the_cpp_sources_says_so_in_one_line(installed, tmp_path):
    proc = _run(installed, tmp_path, "bench", "codec")
    assert proc.returncode == EXIT_FAILED
    err = proc.stderr.strip()
    assert err.count("\n") == 0 and "Traceback" not in err, err
    assert err.startswith("error: ") and "firmware sources of a pentabot checkout" in err
