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
