"""The background log writer: rows, events and deferred rows written in order by its thread,
everything written on close, a bounded queue that drops and says so, writer errors raised."""

from __future__ import annotations

import pytest

from pentabot.host.log_writer import BackgroundLog


class _Log:
    def __init__(self, fail_at: int = -1) -> None:
        self.rows: list[dict] = []
        self.closed = False
        self.fail_at = fail_at
        self.path = "here.csv"

    def row(self, values: dict) -> None:
        if len(self.rows) == self.fail_at:
            self.fail_at = -1
            raise OSError("disk full")
        self.rows.append(values)

    def event(self, name: str, **values) -> None:
        self.row({"event": name, **values})

    def close(self) -> None:
        self.closed = True


def test_rows_events_and_deferred_rows_arrive_in_order_by_close() -> None:
    inner = _Log()
    log = BackgroundLog(inner, poll_s=0.001)
    for k in range(500):
        if k % 100 == 0:
            log.event("mark", detail=str(k))
        if k % 2:
            log.defer(lambda i, sq: {"cycle": i, "sq": sq}, k, k * k)
        else:
            log.row({"cycle": k})
    assert log.path == "here.csv"          # other attributes are the wrapped log's
    log.close()
    assert inner.closed
    cycles = [r["cycle"] for r in inner.rows if "cycle" in r]
    assert cycles == list(range(500))
    assert [r["sq"] for r in inner.rows if "sq" in r] == [k * k for k in range(1, 500, 2)]
    marks = [i for i, r in enumerate(inner.rows) if r.get("event") == "mark"]
    assert [inner.rows[i + 1]["cycle"] for i in marks] == [0, 100, 200, 300, 400]


def test_a_full_queue_drops_rows_and_says_so() -> None:
    inner = _Log()
    log = BackgroundLog(inner, max_pending=10, poll_s=10.0)   # the writer sleeps: the queue fills
    for k in range(25):
        log.row({"cycle": k})
    assert log.dropped >= 15 - 1
    log.close()
    over = [r for r in inner.rows if r.get("event") == "log_overflow"]
    assert len(over) == 1 and f"{log.dropped} rows dropped" in over[0]["detail"]


def test_a_writer_error_is_raised_on_close_and_later_rows_still_written() -> None:
    inner = _Log(fail_at=3)
    log = BackgroundLog(inner, poll_s=0.001)
    for k in range(10):
        log.row({"cycle": k})
    with pytest.raises(OSError, match="disk full"):
        log.close()
    assert [r["cycle"] for r in inner.rows] == [0, 1, 2, 4, 5, 6, 7, 8, 9]


def test_under_a_real_time_loop_the_writer_takes_the_lowest_real_time_priority(tmp_path) -> None:
    """A normal-priority writer holding the GIL while the real-time loop waits for it would
    wait behind every other process (priority inversion): it runs at SCHED_FIFO 1 instead."""
    import os
    import subprocess
    import sys

    code = """
import os, sys, threading
os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(5))
from pentabot.host.log_writer import BackgroundLog
seen = []
class L:
    def row(self, v):
        seen.append(os.sched_getscheduler(0) == os.SCHED_FIFO and os.sched_getparam(0).sched_priority)
    def event(self, name, **v): self.row(v)
    def close(self): pass
log = BackgroundLog(L(), poll_s=0.001)
log.row({"cycle": 0})
log.close()
print(seen[0], os.sched_getparam(0).sched_priority)
"""
    probe = subprocess.run([sys.executable, "-c", "import os; os.sched_setscheduler(0, os.SCHED_FIFO, "
                            "os.sched_param(1))"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip("SCHED_FIFO is not permitted here (root or CAP_SYS_NICE)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ}).stdout.split()
    assert out == ["1", "5"]   # the writer at 1, the loop's thread still at its own 5


def test_the_writer_hands_queued_rows_to_a_batch_writer_in_order(tmp_path) -> None:
    from pentabot.host.run_log import RunLog

    inner = RunLog.open(tmp_path / "t.csv", ["cycle", "t_s", "pos_x_m"], {}, mcap=True)
    log = BackgroundLog(inner, poll_s=0.05)
    for k in range(300):   # queued faster than one poll: the writer meets batches
        log.row({"cycle": k, "t_s": k * 1e-3, "pos_x_m": 1e-4 * k})
        if k == 150:
            log.event("mark")
    log.close()
    from pentabot.host.telemetry_log import read_log

    for path in (tmp_path / "t.csv", tmp_path / "t.mcap"):
        _, rows = read_log(path)
        cycles = [r["cycle"] for r in rows if not r["event"]]
        assert cycles == [str(k) for k in range(300)], path
        mark = next(r for r in rows if r["event"] == "mark")
        assert float(mark["t_s"]) == 0.15   # an event carries the time of the cycle before it
