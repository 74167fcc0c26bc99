"""`pentabot bench jitter`: the machine's wake-up lateness, the floor under every deadline figure."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from pentabot.bench.jitter import missed_periods, spin_stalls_s, wake_lateness_s
from pentabot.cli import main


def test_wake_ups_keep_their_phase_and_are_never_early() -> None:
    t0 = time.perf_counter()
    late = wake_lateness_s(0.002, 25)
    elapsed = time.perf_counter() - t0
    assert late.shape == (25,)
    assert np.all(late >= 0)                 # a wake-up before its deadline would hide lateness
    assert elapsed >= 25 * 0.002             # absolute deadlines: 25 periods, not 25 sleeps of "about" one


def test_the_command_prints_and_writes_its_figures(tmp_path: Path, capsys) -> None:
    out = tmp_path / "jitter.json"
    assert main(["bench", "jitter", "--duration-s", "0.05", "--period-ms", "1", "--spin-s", "0.05",
                 "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "50 wake-ups every 1 ms" in text and "p99.9" in text
    doc = json.loads(out.read_text())
    assert doc["wakeups"] == 50
    rows = {r["stat"]: r["us"] for r in doc["tables"][0]["rows"]}
    assert set(rows) == {"p50", "p99", "p99.9", "max"}
    assert 0 <= rows["p50"] <= rows["p99"] <= rows["p99.9"] <= rows["max"]
    assert "stalls of a spinning loop" in text and "deadlines the machine alone makes a loop miss" in text
    assert doc["floor_periods"] == 50 and 0 <= doc["floor_missed_no_work"] <= doc["floor_missed_with_work"] <= 50
    stalls = {r["stat"]: r["value"] for r in doc["tables"][1]["rows"]}
    assert stalls["gaps > 1 ms per s"] <= stalls["gaps > 100 us per s"]


def test_missed_periods_counts_the_periods_stalls_leave_too_little_cpu_in():
    T = 0.001
    starts, lengths = np.array([0.0102, 0.0300, 0.0500]), np.array([0.0025, 0.0003, 0.0004])
    # 10.2..12.7 ms: period 10 loses 0.8 ms, 11 all of it, 12 0.7 ms; 30.0..30.3: 0.3 ms; 50.0..50.4: 0.4 ms
    assert missed_periods(starts, lengths, T, 0.0) == 1            # only period 11 had no CPU at all
    assert missed_periods(starts, lengths, T, 0.5e-3) == 3         # a loop needing 0.5 ms: periods 10, 11, 12
    assert missed_periods(starts, lengths, T, 0.75e-3) == 5        # needing 0.75 ms: also 30 and 50
    # two stalls in one period add up
    assert missed_periods(np.array([0.0001, 0.0005]), np.array([0.0003, 0.0003]), T, 0.5e-3) == 1
    assert missed_periods(np.zeros(0), np.zeros(0), T, 0.5e-3) == 0


def test_the_stall_loop_reports_gaps_with_their_start():
    starts, lengths = spin_stalls_s(0.02, 0.001, threshold_s=0.0)   # every reading a "stall": all returned
    assert starts.size == lengths.size > 10
    assert np.all(lengths >= 0) and np.all(np.diff(starts) >= 0) and starts[-1] < 0.03
