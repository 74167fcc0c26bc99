"""The telemetry log: every column named, unknown columns refused, truncated tails tolerated."""

from __future__ import annotations

import pytest

from pentabot.errors import UsageError
from pentabot.host.telemetry_log import TelemetryLog, read_log


def test_rows_round_trip_with_header_and_meta(tmp_path):
    with TelemetryLog(tmp_path / "a.csv", ["cycle", "pos_x_m"], {"scenario": "2d"}) as log:
        log.row({"cycle": 0, "pos_x_m": 0.001})
        log.event("stop", cycle=1)
    meta, rows = read_log(tmp_path / "a.csv")
    assert meta["scenario"] == "2d" and meta["columns"] == ["event", "cycle", "pos_x_m"]
    assert rows[0] == {"event": "", "cycle": "0", "pos_x_m": "0.001"}
    assert rows[1]["event"] == "stop"


def test_unknown_column_is_an_error_not_silent_loss(tmp_path):
    with TelemetryLog(tmp_path / "a.csv", ["cycle"]) as log, pytest.raises(KeyError, match="pos_y_m"):
        log.row({"pos_y_m": 1.0})


def test_a_torn_last_line_is_skipped(tmp_path):
    with TelemetryLog(tmp_path / "a.csv", ["cycle", "x"]) as log:
        log.row({"cycle": 0, "x": 1.5})
    with open(tmp_path / "a.csv", "a") as fh:
        fh.write(",1")  # power lost mid-line
    _, rows = read_log(tmp_path / "a.csv")
    assert len(rows) == 1


def test_missing_log_is_a_clear_error(tmp_path):
    with pytest.raises(UsageError, match="not found"):
        read_log(tmp_path / "none.csv")
