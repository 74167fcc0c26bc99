"""`pentabot bench jitter`: the machine's wake-up lateness, the floor under every deadline figure."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from pentabot.bench.jitter import wake_lateness_s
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
    assert main(["bench", "jitter", "--duration-s", "0.05", "--period-ms", "1", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "50 wake-ups every 1 ms" in text and "p99.9" in text
    doc = json.loads(out.read_text())
    assert doc["wakeups"] == 50
    rows = {r["stat"]: r["us"] for r in doc["tables"][0]["rows"]}
    assert set(rows) == {"p50", "p99", "p99.9", "max"}
    assert 0 <= rows["p50"] <= rows["p99"] <= rows["p99.9"] <= rows["max"]
