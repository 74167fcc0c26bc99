"""`run --realtime`: each request is granted or refused on its own, with a line saying which
and why; run in a child process so the test process keeps its own scheduling."""

from __future__ import annotations

import json
import os
import subprocess
import sys

CHILD = """
import json, os, sys
from pentabot.host.realtime import request_realtime
r = request_realtime(priority=5, cpu=int(sys.argv[1]), lock_memory=False)
print(json.dumps({"lines": r.lines(), "granted": r.granted, "refused": r.refused,
                  "affinity": sorted(os.sched_getaffinity(0)), "policy": os.sched_getscheduler(0),
                  "switch_s": sys.getswitchinterval()}))
"""


def child(cpu: int) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, str(cpu)], capture_output=True, text=True, check=True,
                         env={**os.environ}).stdout
    return json.loads(out.strip().splitlines()[-1])


def test_each_request_is_reported_granted_or_refused_with_the_outcome_in_force():
    cpu = sorted(os.sched_getaffinity(0))[0]
    got = child(cpu)
    assert len(got["lines"]) == 5 and all(line.startswith("realtime: ") for line in got["lines"])
    assert got["lines"][4] == "realtime: gil switch interval 0.1 ms"
    assert set(got["granted"]) | set(got["refused"]) == {"scheduler", "affinity"}
    assert "affinity" in got["granted"] and got["affinity"] == [cpu]
    assert abs(got["switch_s"] - 1e-4) < 1e-9
    if "scheduler" in got["granted"]:
        assert got["policy"] == os.SCHED_FIFO and "SCHED_FIFO priority 5" in got["lines"][0]
    else:
        assert got["policy"] == os.SCHED_OTHER and "refused" in got["lines"][0] and "rtprio" in got["lines"][0]


def test_a_cpu_outside_the_allowed_set_is_refused_naming_it():
    got = child(4096)
    assert "affinity" in got["refused"]
    assert "CPU 4096 refused: not among the allowed CPUs" in got["lines"][1]


def test_cpu_meter_measures_this_process_and_names_the_real_time_cap():
    import time

    from pentabot.host.realtime import CpuMeter

    with CpuMeter() as busy:
        t_end = time.perf_counter() + 0.05
        while time.perf_counter() < t_end:
            pass
    with CpuMeter() as idle:
        time.sleep(0.05)
    assert busy.share > idle.share and 0.0 <= idle.share < busy.share
    assert "% of a CPU during the loop" in idle.line()
    idle.share = 0.5
    assert "real-time cap" not in idle.line()
    idle.share = 0.93
    assert "real-time cap (95 %)" in idle.line() and "sched_rt_runtime_us = -1" in idle.line()
