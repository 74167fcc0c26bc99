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


def test_a_batch_is_one_write_of_the_same_lines_and_a_bad_row_loses_only_itself(tmp_path, monkeypatch):
    import math
    import os

    import numpy as np

    values = [{"cycle": k, "x": v} for k, v in enumerate([1.5, math.nan, np.float64(0.25), -math.inf])]
    with TelemetryLog(tmp_path / "one.csv", ["cycle", "x"]) as log:
        for v in values:
            log.row(v)
    writes = []
    real_write = os.write
    monkeypatch.setattr(os, "write", lambda fd, data: writes.append(data) or real_write(fd, data))
    with TelemetryLog(tmp_path / "batch.csv", ["cycle", "x"]) as log:
        writes.clear()
        log.write_rows(values)
        assert len(writes) == 1   # the whole batch in one system call
        with pytest.raises(KeyError, match="bogus"):
            log.write_rows([{"cycle": 9, "x": 1.0}, {"bogus": 1}, {"cycle": 10}])
    assert (tmp_path / "batch.csv").read_text().splitlines()[:5] == (tmp_path / "one.csv").read_text().splitlines()
    _, rows = read_log(tmp_path / "batch.csv")
    assert [r["x"] for r in rows] == ["1.5", "nan", "0.25", "-inf", "1.0", ""]
    assert [r["cycle"] for r in rows][-2:] == ["9", "10"]
