"""Shared pytest fixtures: building the C/C++ targets the tests need, once per session; and the
`serial` marker on the tests that measure the wall clock.

`make test` runs the suite in two passes: first the `serial` tests alone, one process per file
(scripts/run_serial_tests.py), on a machine nothing else of the suite has touched yet, then the
rest on all cores (pytest-xdist, a file's tests in one process). The serial ones keep time the way a rig forces it
(wall-clock HIL runs, deadlines, latency from a click to the coils off, a process killed mid-run),
so a second test process on the same two cores would measure the machine, not the code. On a
shared VM even alone they meet its stalls now and then (a 50-100 ms one loses the ball at 10 ms):
`make test` runs a failed one once more (`--reruns 1`, pytest-rerunfailures; the summary counts
the reruns), and a second failure fails the suite.
`pytest` by itself runs all of them in one process.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BUILD = ROOT / "build"


# Files whose every test runs against the wall clock, and single tests elsewhere that do.
SERIAL_FILES = {
    "test_hil.py", "test_daemon_browser.py", "test_daemon_soak.py", "test_bench_latency.py", "test_bench_jitter.py",
    "test_realtime_budget.py", "test_realtime_request.py", "test_spin_wait.py", "test_frame_sync.py",
}
# (`board duty --hold` feeds the board's 100 ms watchdog from a normal-priority process: beside
# the parallel pass it once went 100 ms without a send and the board tripped comm_timeout)
SERIAL_TESTS = {
    "test_run_command_survives_kill_9_with_a_readable_log", "test_duty_holds_while_feeding_the_watchdog_then_zero",
}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.path.name in SERIAL_FILES or item.name.split("[")[0] in SERIAL_TESTS:
            item.add_marker(pytest.mark.serial)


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
