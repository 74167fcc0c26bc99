"""The hypervisor's steal counters: read per CPU from /proc/stat's layout, sampled over a run,
and missing where the kernel does not report them (the HIL report then leaves the line out)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from pentabot.sil.steal_monitor import TICK_S, StealMonitor, read_steal_s, steal_in

STAT = """cpu  100 0 50 1000 3 0 2 {total} 0 0
cpu0 50 0 25 500 1 0 1 {c0} 0 0
cpu1 50 0 25 500 2 0 1 {c1} 0 0
intr 12345
"""


def test_steal_is_read_per_cpu_in_seconds(tmp_path):
    stat = tmp_path / "stat"
    stat.write_text(STAT.format(total=30, c0=10, c1=20))
    assert read_steal_s(stat) == pytest.approx({"cpu0": 10 * TICK_S, "cpu1": 20 * TICK_S})
    stat.write_text("cpu  1 2 3\ncpu0 1 2 3\n")          # an old kernel: no steal field
    assert read_steal_s(stat) is None
    assert read_steal_s(tmp_path / "absent") is None


def test_the_monitor_samples_what_was_stolen_since_it_started(tmp_path):
    stat = tmp_path / "stat"
    stat.write_text(STAT.format(total=30, c0=10, c1=20))
    mon = StealMonitor(period_s=0.001, path=stat).start()
    assert mon.available and mon.cpus == ["cpu0", "cpu1"]
    time.sleep(0.02)
    stat.write_text(STAT.format(total=33, c0=13, c1=20))   # 3 ticks taken from cpu0
    time.sleep(0.02)
    mon.stop()
    t, st = mon.samples()
    assert st.shape == (t.size, 2) and t.size >= 3 and np.all(np.diff(t) >= 0)
    assert st[0] == pytest.approx([0, 0]) and st[-1] == pytest.approx([3 * TICK_S, 0])
    assert steal_in(t, st, t[0] - 1, t[-1] + 1) == pytest.approx(3 * TICK_S)
    assert not StealMonitor(path=tmp_path / "absent").start().available


def test_steal_is_attributed_within_a_tick_of_the_interval():
    t = np.round(np.arange(0.0, 0.2, 0.005), 6)
    st = np.zeros((t.size, 1))
    st[t >= 0.1] = 0.01
    assert steal_in(t, st, 0.090, 0.095) == pytest.approx(0.01)   # counted at 0.1: within a tick after
    assert steal_in(t, st, 0.050, 0.060) == 0.0                   # well before it
    assert steal_in(t, st, 0.150, 0.160) == 0.0                   # well after it


def test_the_note_gives_the_total_its_share_and_each_cpu():
    from pentabot.sil.steal_monitor import steal_note, steal_taken_s

    taken = steal_taken_s({"cpu0": 1.0, "cpu1": 2.0}, {"cpu0": 1.2, "cpu1": 2.0})
    assert taken == pytest.approx({"cpu0": 0.2, "cpu1": 0.0})
    note = steal_note(taken, 10.0)
    assert note is not None and "200 ms taken from the CPUs in 10.0 s (cpu0 200, cpu1 0 ms; 1.0 %" in note
    assert steal_taken_s(None, {"cpu0": 1.0}) is None and steal_note(None, 1.0) is None
