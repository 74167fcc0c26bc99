"""Building the firmware's make targets (the AVR image, the native emulator, benches, the
simavr harness) from the checkout's sources: one function every caller uses."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from pentabot.errors import PentabotError
from pentabot.source_tree import build_dir, require_checkout


class BuildError(PentabotError):
    """A firmware make target could not be built."""


def firmware_dir(what: str = "building the firmware") -> Path:
    """The checkout's firmware/ folder (or a one-line error naming what needs it)."""
    return require_checkout(what) / "firmware"


def make_command(target: str, build: Path | None = None, **variables: str | int) -> list[str]:
    """The make command line for `target` (a phony target or a path under the build folder)."""
    cmd = ["make", "-C", str(firmware_dir(f"make {Path(target).name}")), f"BUILD={build or build_dir()}"]
    cmd += [f"{k}={v}" for k, v in variables.items()]
    return cmd + [str(target)]


def make(target: str, build: Path | None = None, tools: tuple[str, ...] = ("make", "g++"),
         **variables: str | int) -> None:
    """Run make for `target` (incremental, so cheap when up to date); BuildError on failure."""
    missing = [t for t in tools if shutil.which(t) is None]
    if missing:
        raise BuildError(f"building {Path(target).name} needs {' and '.join(missing)} "
                         "(Debian packages: scripts/install-system-deps.sh)")
    proc = subprocess.run(make_command(target, build, **variables), capture_output=True, text=True)
    if proc.returncode != 0:
        raise BuildError(f"make {Path(target).name} failed:\n{proc.stdout[-2000:]}{proc.stderr[-2000:]}")


def native_binary(name: str) -> Path:
    """Build and return build/native/NAME (pentabot-emulator, bench-codec, ...)."""
    path = build_dir() / "native" / name
    make(str(path))
    if not path.exists():
        raise BuildError(f"make did not produce {path}")
    return path


def emulator_binary() -> Path:
    """The emulator binary, brought up to date first: never a stale build."""
    return native_binary("pentabot-emulator")
