"""`pentabot bench link` runs end to end and prints one row per pacing (figures, not thresholds)."""

from __future__ import annotations

import re

from pentabot.cli import main
from pentabot.bench.link import wire_time_s


def test_bench_link_prints_percentiles_per_pacing(build_target, capsys):
    build_target("native")
    assert main(["bench", "link", "--n", "20", "--warmup", "2", "--bauds", "0", "1000000"]) == 0
    out = capsys.readouterr().out
    rows = {
        m.group(1): [float(x) for x in m.group(2).split()]
        for m in re.finditer(r"^\s*(unpaced|1000000 Bd)\s+([\d. ]+)$", out, re.M)
    }
    assert set(rows) == {"unpaced", "1000000 Bd"}
    p50, p99, mx, floor, ratio = rows["1000000 Bd"]
    assert 0 < p50 <= p99 <= mx
    assert floor == round(wire_time_s(1000000) * 1e3, 3)
    assert p50 >= floor  # no round trip beats the bytes on the wire
    assert rows["unpaced"][4] == 1.0


def test_wire_floor_counts_both_frames():
    # set_duties (16 bytes) + duties_ack (18 bytes), 10 bits per byte
    assert abs(wire_time_s(115200) - 34 * 10 / 115200) < 1e-12
    assert wire_time_s(0) == 0.0


def test_a_host_pause_past_the_default_watchdog_does_not_end_the_run(build_target, monkeypatch):
    # a loaded CI machine once paused the bench >100 ms between round trips: comm_timeout latched
    # and the next set_duties was refused (NAK in_fault)
    import time

    from pentabot.bench.link import measure
    from pentabot.host.link import BoardLink
    from pentabot.protocol import DEFAULT_WATCHDOG_TIMEOUT_MS

    build_target("native")
    original = BoardLink.set_duties_and_wait
    calls = []

    def paused(self, duties, timeout_s=0.5):
        calls.append(1)
        if len(calls) == 4:
            time.sleep(1.5 * DEFAULT_WATCHDOG_TIMEOUT_MS / 1e3)
        return original(self, duties, timeout_s)

    monkeypatch.setattr(BoardLink, "set_duties_and_wait", paused)
    rtt = measure(0, n=10, warmup=2)
    assert len(calls) >= 12 and (rtt > 0).all()  # (+1: the stop on close)
