"""`pentabot bench latency` runs all its cycles: back to back past the point where the link's
sequence numbers have wrapped several times with its reader far behind (it used to stop at
cycle 1311 with a false duty_mismatch), and paced, synced to the replayed frames."""

from __future__ import annotations

import re

import pytest

from pentabot.cli import main


@pytest.mark.parametrize("period_ms, cycles", [("0", 1500), ("1", 200)])
def test_bench_latency_runs_all_its_cycles(capsys: pytest.CaptureFixture[str], period_ms: str, cycles: int) -> None:
    assert main(["bench", "latency", "--scenario", "2d", "--cycles", str(cycles), "--period-ms", period_ms,
                 "--camera-size", "320x240"]) == 0
    out = capsys.readouterr().out
    assert f"{cycles} cycles (done)" in out, out
    assert "stopped early" not in out
    assert ("synced to frame arrival" in out) == (period_ms != "0")
    for stage in ("detection", "estimation", "observation", "inference", "encode + write", "total"):
        assert re.search(rf"^\s+{re.escape(stage)}.*\d+\s+\d+\s+\d+$", out, re.M), stage
    assert "load average" in out
    assert "loop thread CPU" in out and "interleaved runs" not in out   # one run: its own table, no comparison
    from pentabot.sil.steal_monitor import read_steal_s

    # where the kernel counts it, the time the hypervisor took meanwhile (the figures' validity)
    assert ("hypervisor steal:" in out) == (read_steal_s() is not None)


def test_bench_latency_compares_spin_settings_interleaved(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "latency", "--scenario", "2d", "--cycles", "60", "--period-ms", "1", "--camera-size",
                 "320x240", "--spin-us", "0", "300", "--repeats", "2"]) == 0
    out = capsys.readouterr().out
    assert "medians over 2 interleaved runs per setting" in out and "ratio 300/0" in out
    assert re.search(r"^\s+total\s+\d+ / \d+\s+\d+ / \d+\s+[\d.]+ / [\d.]+$", out, re.M), out
    assert "spin 300 us:" in out and "loop thread CPU" in out


def test_bench_latency_runs_a_model_based_controller_on_the_replay(capsys: pytest.CaptureFixture[str]) -> None:
    """The replayed ball does not respond to the commands: the commanded acceleration a model-based
    controller hands its tracker must not move the estimate (it left the workspace at 1e11 mm
    within 7 cycles at 1 ms)."""
    assert main(["bench", "latency", "--scenario", "2d", "--controller", "model", "--cycles", "60",
                 "--period-ms", "1", "--camera-size", "320x240"]) == 0
    out = capsys.readouterr().out
    assert "60 cycles (done)" in out and "stopped early" not in out, out
    assert re.search(r"^\s+inference\s+\d+\s+\d+\s+\d+$", out, re.M), out
