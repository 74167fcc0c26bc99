"""The daemon over time and across a crash: a short soak (the long one is `pentabot bench
daemon-soak`), and a daemon killed with SIGKILL mid-run: the board's watchdog switches the
coils off, and a new daemon on the same board comes up idle."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from pentabot.bench.daemon_soak import report, soak
from pentabot.daemon.client import spawned_daemon


@pytest.mark.slow
def test_short_soak_no_missed_stop_no_leak(tmp_path):
    rep = soak(minutes=0.3, run_s=6.0, fast=True, seed=1, out=tmp_path, wall_limit_s=240)
    print(report(rep))
    assert rep.alive and rep.missed_stops == []
    assert rep.runs >= 3 and sum(rep.ended.values()) == rep.runs
    assert rep.ended["stop"] >= 1 and rep.ended["estop"] >= 1 and rep.estop_ack_ms
    rss = rep.rss_mb()
    assert rss[-1] - rss[0] < 150, f"resident memory grew {rss[-1] - rss[0]:.0f} MB in {rep.runs} runs"
    assert rep.csv_bytes > 0 and rep.mcap_bytes > 0


def test_killed_daemon_leaves_coils_off_and_a_new_one_comes_up_idle(tmp_path):
    from pentabot.firmware.emulator import EmulatorProcess

    with EmulatorProcess() as emu:
        with spawned_daemon(tmp_path / "first", emulator=emu) as (client, _, proc):
            client.take_control("t")
            client.post("/api/run/start", {"hold_m": [0.0, -0.075], "duration_s": 60})
            client.wait_for(lambda s: bool(s["run"] and (s["run"]["cycles"] or 0) > 30), 30, "cycles")
            assert np.any(emu.applied_duties()[1])
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
            t_kill = time.monotonic()
            while np.any(emu.applied_duties()[1]):
                assert time.monotonic() - t_kill < 3.0, "the board's watchdog switched the coils off"
                time.sleep(0.02)
        with spawned_daemon(tmp_path / "second", emulator=emu) as (client, _, _):
            st = client.status()
            assert st["state"] == "idle" and st["run"] is None and st["control"] is None
            time.sleep(0.5)
            assert not np.any(emu.applied_duties()[1]), "a restarted daemon energizes nothing"
