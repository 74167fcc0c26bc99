"""`pentabot hil`: the figures from synthetic records (exact), and a short wall-clock run of the
whole thing (world process, emulator at 1 Mbaud, an unchanged `pentabot run`) that holds the
ball and reports every figure."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from pentabot.host.control_loop import log_columns
from pentabot.host.telemetry_log import TelemetryLog
from pentabot.sil.hil_report import analyze

PWM_TOP = 1999


def _record(t_exp, truth, released, frame_period_s=0.01):
    return {"t_exposure_s": np.asarray(t_exp, float), "truth_m": np.asarray(truth, float),
            "released_at_s": released, "frame_period_s": frame_period_s, "tick_late_s": np.zeros(3),
            "late_steps": 0}


# Stops that say the machine did not keep time (a VM stall past the board's watchdog), not that the loop broke.
TIMING_STOPS = ("firmware_fault: board reported fault(s): comm_timeout", "board_behind", "link_stall")


def test_figures_from_known_records(tmp_path):
    """Ten cycles at 10 ms: an overrun pushes cycle 3's command into slot 4, slots 5 and 6 have
    none; each command is applied 1.5 ms after its send, frames are exposed 12 ms before."""
    period = 0.01
    # a first (start-up) cycle 50 ms before, not counted; then a gap: slots 5 and 6 missed
    starts = np.array([-5, 0, 1, 2, 3, 4, 7, 8, 9, 10, 11]) * period + 100.0
    work = np.full(11, 0.002)
    work[0] = 0.03
    work[4] = 0.012                                                       # one overrun
    t_send = starts + work
    t_exp = starts - 0.012
    duty = np.linspace(0.1, 0.5, 11)                                      # a new duty every cycle
    log = TelemetryLog(tmp_path / "t.csv", log_columns(2, 5, 23, ["faults"]))
    for k in range(11):
        log.row({"cycle": k, "t_s": t_exp[k], "t_capture": starts[k], "t_send": t_send[k],
                 "target_x_m": 0.0, "target_y_m": 0.05, **{f"duty_{i}": duty[k] if i == 0 else 0.0 for i in range(5)}})
    log.event("stop", detail="done: run complete")
    log.event("link_stats", detail=json.dumps({"rtt_p50_ms": 1.0, "rtt_p99_ms": 2.0, "rtt_max_ms": 3.0,
                                                "rtt_count": 10}))
    log.close()
    applied_t = t_send + 0.0015
    counts = np.zeros((11, 5), int)
    counts[:, 0] = np.rint(duty * PWM_TOP)
    # the ball: 1 mm from the target all along (released 2 s before the frames)
    truth = np.tile([0.001, 0.05], (11, 1))
    rep = analyze(tmp_path / "t.csv", _record(t_exp, truth, released=90.0), applied_t, counts, period, 5, PWM_TOP)
    assert rep.cycles == 10 and rep.stop.startswith("done")
    assert rep.deadline_misses == 3 and rep.overruns == 1
    assert rep.miss_fraction == pytest.approx(3 / 11)
    assert rep.e2e_n == 10
    assert rep.e2e_p50_ms == pytest.approx(12 + 2 + 1.5, abs=1e-6)
    assert rep.e2e_max_ms == pytest.approx(12 + 12 + 1.5, abs=1e-6)
    assert rep.work_max_ms == pytest.approx(12.0)
    assert rep.interval_max_ms == pytest.approx(30, abs=1e-6)   # cycle 4 -> 7
    assert rep.rtt_p99_ms == 2.0 and rep.rtt_count == 10
    assert rep.held and rep.hold_rms_m == pytest.approx(0.001)
    # a ball 8 mm off is not held, and a run that stopped on a fault is not either
    far = analyze(tmp_path / "t.csv", _record(t_exp, truth + [0.008, 0], 90.0), applied_t, counts, period, 5, PWM_TOP)
    assert not far.held
    # one excursion of 16 mm (the ball hit a wall and came back) is not holding, small rms or not
    bump = np.tile([0.0, 0.05], (11, 1))
    bump[5, 0] = 0.016
    rep_bump = analyze(tmp_path / "t.csv", _record(t_exp, bump, 90.0), applied_t, counts, period, 5, PWM_TOP)
    assert rep_bump.hold_rms_m < 0.005 and not rep_bump.held
    assert any(line.startswith("  deadline misses     3") for line in rep.lines())
    assert not any("machine steal" in line for line in rep.lines())   # not sampled: no line
    # the hypervisor took 20 ms (one tick on each of two CPUs) during the 4 -> 7 gap only: its two
    # misses are put down to it, the overrun's (slot 3) is not
    t_st = np.round(np.arange(99.9, 100.2, 0.005), 6)
    st = np.zeros((t_st.size, 2))
    st[t_st >= 100.065] = [0.01, 0.01]
    stolen = analyze(tmp_path / "t.csv", _record(t_exp, truth, released=90.0), applied_t, counts, period, 5,
                     PWM_TOP, steal=(t_st, st))
    assert stolen.steal_ms == pytest.approx(20.0) and stolen.steal_per_cpu_ms == pytest.approx([10.0, 10.0])
    assert stolen.misses_in_steal == 2
    assert any("20 ms taken by the hypervisor (cpu0 10, cpu1 10 ms); 2 of 3 misses" in line for line in stolen.lines())


def test_a_command_the_board_never_applied_is_not_matched(tmp_path):
    period = 0.01
    starts = np.arange(6) * period + 10.0
    log = TelemetryLog(tmp_path / "t.csv", log_columns(2, 5, 23, []))
    for k in range(6):
        log.row({"cycle": k, "t_s": starts[k] - 0.01, "t_capture": starts[k], "t_send": starts[k] + 0.001,
                 "target_x_m": 0.0, "target_y_m": 0.0, **{f"duty_{i}": 0.1 * (k + 1) if i == 0 else 0.0
                                                         for i in range(5)}})
    log.close()
    counts = np.zeros((6, 5), int)
    counts[:, 0] = np.rint(0.1 * np.arange(1, 7) * PWM_TOP)
    counts[3, 0] += 7                             # the board applied something else for cycle 3
    rep = analyze(tmp_path / "t.csv", _record(starts - 0.01, np.zeros((6, 2)), float("nan")), starts + 0.002,
                  counts, period, 5, PWM_TOP)
    assert rep.e2e_n == 4
    assert not rep.held and any("never released" in n for n in rep.notes)


def _fifo_permitted() -> bool:
    import subprocess
    import sys

    code = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))"
    return subprocess.run([sys.executable, "-c", code], capture_output=True).returncode == 0


@pytest.mark.skipif(not hasattr(os, "sched_setscheduler") or not _fifo_permitted(),
                    reason="a wall-clock loop on a shared machine needs SCHED_FIFO (root or CAP_SYS_NICE)")
def test_a_short_wall_clock_run_holds_the_ball_and_reports_its_figures(tmp_path):
    from pentabot.sil.hil import HilSettings, run_hil

    rep = run_hil(HilSettings(scenario="2d", duration_s=3.0, realtime=True, out=tmp_path, seed=1), echo=False)
    n = rep.cycles
    if rep.stop.startswith("done"):
        assert n == 299, rep.lines()   # the start-up cycle not counted
    else:
        # a VM stall longer than the board's 100 ms watchdog ends the run with a timing stop: the machine,
        # not the loop; the figures are still checked on what ran
        assert rep.stop.startswith(TIMING_STOPS) and n >= 20, rep.lines()
    kept_time = rep.interval_max_ms < 30.0 and rep.deadline_misses < 0.03 * n
    if rep.stop.startswith("done") and kept_time:
        assert rep.held, rep.lines()       # the machine kept time: a working loop holds the ball
    elif rep.stop.startswith("done"):
        # VM stalls of several periods (`pentabot bench jitter` shows 50-100 ms ones on shared machines)
        # can swing the ball out of the hold band; the loop must not have lost it
        world = np.load(tmp_path / "world.npz")
        t, truth = world["t_exposure_s"], world["truth_m"]
        last = truth[t >= t[-1] - 0.5]
        assert np.max(np.linalg.norm(last - truth[0], axis=1)) < 0.03, rep.lines()
    assert rep.interval_p50_ms == pytest.approx(10.0, abs=0.5)
    # the miss count is the log's: every gap of n periods between two sent commands misses n - 1
    import csv
    with open(tmp_path / "telemetry.csv", newline="") as f:
        sent = [float(r["t_send"]) for r in csv.DictReader(line for line in f if not line.startswith("#"))
                if not r.get("event") and r.get("t_send") not in (None, "", "nan")][1:]
    gaps = [round((b - a) / 0.010) for a, b in zip(sent, sent[1:], strict=False)]
    assert rep.deadline_misses == sum(max(g - 1, 0) for g in gaps)
    # figures are the bench's; this only catches a broken loop: misses whose gap the hypervisor took CPU time
    # from (steal, measured in the run) are the machine's (63 % steal in one 3 s CI run: all 50 misses in it)
    assert rep.deadline_misses - rep.misses_in_steal < 0.1 * n + 5
    # exposure -> PWM: at least the camera's 10 ms latency, at most that plus a period of phase, the work and the link
    assert rep.e2e_n >= 0.8 * (n - 1) and 10.0 < rep.e2e_p50_ms < 10.0 + 10.0 + 5.0
    assert rep.rtt_count >= 0.8 * n and np.isfinite(rep.rtt_p50_ms)
    assert rep.frames_exposed >= 0.9 * n
    saved = json.loads((tmp_path / "report.json").read_text())
    assert saved["cycles"] == n and (tmp_path / "telemetry.csv").exists()
    from pentabot.sil.steal_monitor import read_steal_s

    if read_steal_s() is not None:   # the kernel reports steal: the run's is measured, per CPU
        assert np.isfinite(rep.steal_ms) and len(rep.steal_per_cpu_ms) == len(read_steal_s() or {})
        assert 0 <= rep.misses_in_steal <= rep.deadline_misses


@pytest.mark.avr
@pytest.mark.skipif(not hasattr(os, "sched_setscheduler") or not _fifo_permitted(),
                    reason="a wall-clock loop on a shared machine needs SCHED_FIFO (root or CAP_SYS_NICE)")
def test_the_same_loop_through_the_avr_image_in_simavr(tmp_path):
    """--board simavr: the real AVR image behind the pty, its applied duties decoded from the
    registers by the harness; the world takes them and the report matches the host's commands
    to them (a wrong decoding or clock would match none)."""
    from pentabot.sil.hil import HilSettings, run_hil

    rep = run_hil(HilSettings(scenario="2d", duration_s=3.0, realtime=True, out=tmp_path, seed=1, board="simavr"),
                  echo=False)
    if rep.stop.startswith("done"):
        assert rep.cycles == 299, rep.lines()
    else:
        # A VM stall longer than the board's 100 ms watchdog (`pentabot bench jitter` shows 50-100 ms ones on
        # shared machines; simavr is paced to the same wall clock) ends the run with a timing stop: that is the
        # machine, not the decoding this test is about, which must still have matched what did run.
        assert rep.stop.startswith(TIMING_STOPS) and rep.cycles >= 20, rep.lines()
    assert rep.e2e_n >= 0.8 * (rep.cycles - 1) and 10.0 < rep.e2e_p50_ms < 10.0 + 10.0 + 10.0, rep.lines()
    assert rep.rtt_count >= 0.8 * rep.cycles, rep.lines()
    assert any(n.startswith("simavr: ") and "x real time" in n for n in rep.notes), rep.notes


def test_a_stop_after_simavr_fell_behind_is_put_down_to_the_board():
    from pentabot.sil.hil_simavr import behind_verdict

    summary = {"behind_episodes": 2, "first_behind_s": 3.1, "last_behind_s": 12.4, "behind_limit_ms": 50.0,
               "max_behind_ms": 636.0, "max_behind_at_s": 12.6, "caught_up_s": 13.1, "behind_at_end": 0}
    stop, notes = behind_verdict(summary, "firmware_fault: board reported fault(s): comm_timeout", 12.7)
    assert stop.startswith("board_behind: simavr fell more than 50 ms behind") and "636 ms" in stop
    assert stop.endswith("(the host's log says: firmware_fault: board reported fault(s): comm_timeout)")
    assert notes == []
    # a run that ended by itself keeps its end, with a note
    stop, notes = behind_verdict(summary, "done: run complete", 30.0)
    assert stop == "done: run complete" and "2 time(s)" in notes[0]
    # a fault long after the simulator caught up again is the host's own
    stop, _ = behind_verdict(summary, "ball_lost: ...", 40.0)
    assert stop == "ball_lost: ..."
    # still behind at the end (the episode never ended): put down to the board however long ago it began
    stop, _ = behind_verdict({**summary, "behind_at_end": 1}, "link_stall: ...", 40.0)
    assert stop.startswith("board_behind: ")
    # a simulator that kept up (or an old harness without the figures): nothing changes
    for s in ({"behind_episodes": 0, "first_behind_s": -1.0, "last_behind_s": -1.0}, {}):
        assert behind_verdict(s, "firmware_fault: x", 5.0) == ("firmware_fault: x", [])
