"""The whole stack closed in software: simulator -> rendered frames -> vision -> controller ->
protocol -> firmware emulator -> applied duties -> simulated coils. Every fault ends with the
coils off and a complete log."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pentabot.sil.demo import run_demo
from pentabot.host.control_loop import LOCKSTEP_WATCHDOG_MS
from pentabot.host.safety import StopReason
from pentabot.host.telemetry_log import read_log
from pentabot.model.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def scenario_2d():
    return load_scenario("2d")


def _assert_complete_log(path: Path | None, cycles: int, reason: StopReason) -> None:
    assert path is not None, "the run was given a log path"
    meta, rows = read_log(path)
    assert meta["scenario"] in ("2d", "3d", "transport")
    cycle_rows = [r for r in rows if not r["event"]]
    assert len(cycle_rows) == cycles, "every completed cycle is in the log"
    assert [int(r["cycle"]) for r in cycle_rows] == list(range(cycles))
    assert rows[-1]["event"] == "stop" and rows[-1]["detail"].startswith(reason.value)


def test_closed_loop_levitates_and_tracks_through_emulator(scenario_2d, tmp_path):
    res = run_demo(scenario_2d, "model", switches=2, dwell_s=2.0, seed=3, log_path=tmp_path / "log.csv")
    assert res.loop.reason is StopReason.DONE, res.loop.message
    assert res.loop.cycles == 400  # 4 simulated seconds at 10 ms
    m = res.bench.metrics
    assert np.all(m.rel_error < 0.05), m.rel_error  # tracked: well inside the paper's error
    assert m.success_rate == 1.0  # both targets reached and held
    # the ball stayed levitated: never below the workspace floor (it would rest on it)
    floor = scenario_2d.workspace_center_m[-1] - scenario_2d.workspace_size_m[-1] / 2
    assert res.bench.pos_m[:, -1].min() > floor + 1e-3
    assert res.final_applied is not None and not np.any(res.final_applied), "coils off after the run"
    _assert_complete_log(res.log_path, res.loop.cycles, StopReason.DONE)


@pytest.mark.parametrize("controller", ["model", None])
def test_closed_loop_runs_at_1ms_period(scenario_2d, controller):
    """At 1 ms the demo runs the rig as `pentabot hil --period-ms 1` does (a frame per period) and,
    asked for no controller, picks the policy trained at that period, not the 10 ms one."""
    dwell_s = 0.5 if controller else 1.0   # the policy settles in ~0.4 s (its card), the baseline sooner
    res = run_demo(scenario_2d, controller, switches=1, dwell_s=dwell_s, period_s=0.001)
    if controller is None:
        assert res.controller.endswith("pentabot2d_1ms.onnx"), res.controller
    assert res.loop.reason is StopReason.DONE, res.loop.message
    assert res.loop.cycles == round(dwell_s / 0.001)
    err = np.abs(res.bench.pos_m[-50:] - res.bench.target_m[-50:]).max(axis=0)
    assert np.all(err < 0.05 * scenario_2d.workspace_size_m), err


@pytest.mark.parametrize(
    "fault, reason",
    [
        ("ball-lost", StopReason.BALL_LOST),
        ("fall", StopReason.OUT_OF_WORKSPACE),
        ("nan", StopReason.POLICY_NAN),
        ("stall", StopReason.FIRMWARE_FAULT),
        ("unplug", StopReason.SERIAL_ERROR),
        ("sigterm", StopReason.SIGNAL),
    ],
)
def test_every_fault_stops_safely_with_a_complete_log(scenario_2d, tmp_path, fault, reason):
    res = run_demo(scenario_2d, "model", switches=1, dwell_s=2.0, log_path=tmp_path / "log.csv",
                   inject=fault, inject_at_s=0.5)
    assert res.loop.reason is reason, res.loop.message
    assert 45 <= res.loop.cycles < 200, "stopped soon after the fault, not at the end"
    if fault != "unplug":  # an unplugged board cannot be asked; its own watchdog switches off
        assert res.final_applied is not None and not np.any(res.final_applied), "coils off"
    _assert_complete_log(res.log_path, res.loop.cycles, reason)


def _start_emulator():
    from pentabot.firmware.emulator import EmulatorProcess

    return EmulatorProcess().start()


def _start_run_and_wait_for_cycles(port: str, log: Path, cycles: int = 30) -> subprocess.Popen:
    """`pentabot run` on the emulator with the simulated camera, once `cycles` are logged."""
    proc = subprocess.Popen([sys.executable, "-m", "pentabot.cli", "run", "--port", port, "--camera", "sim",
                             "--controller", "model", "--duration-s", "60", "--log", str(log)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        # cycle rows have an empty first column (event); event rows (start, handover, ...) do not count
        if log.exists() and sum(line.startswith(",") for line in log.read_text().splitlines()[:-1]) >= cycles:
            return proc
        time.sleep(0.1)
    proc.kill()
    pytest.fail(f"pentabot run logged no {cycles} cycles in 60 s: {proc.communicate()[1][-2000:]}")


def test_run_command_survives_kill_9_with_a_readable_log(tmp_path):
    emu = _start_emulator()
    try:
        log = tmp_path / "run.csv"
        proc = _start_run_and_wait_for_cycles(emu.port, log)
        proc.kill()
        proc.wait()
        # > the communication watchdog (`run --camera sim` runs in lock step with the demo's)
        time.sleep(LOCKSTEP_WATCHDOG_MS / 1e3 + 0.2)
        t, applied = emu.applied_duties()
        assert not np.any(applied), "the firmware watchdog switched the coils off"
        _, rows = read_log(log)
        cycles = [r for r in rows if not r["event"]]
        assert len(cycles) >= 30
        assert [int(r["cycle"]) for r in cycles] == list(range(len(cycles))), "no row lost or torn"
        assert all(r["pos_x_m"] != "" for r in cycles)
    finally:
        emu.stop()


def test_run_command_sigint_stops_with_coils_off(tmp_path):
    emu = _start_emulator()
    try:
        log = tmp_path / "run.csv"
        proc = _start_run_and_wait_for_cycles(emu.port, log)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
        assert proc.returncode == 130, err  # the exit-code table: stopped by SIGINT
        assert "signal" in out and "coils off" in out
        _, applied = emu.applied_duties()
        assert not np.any(applied)
        _, rows = read_log(log)
        assert rows[-1]["event"] == "stop" and rows[-1]["detail"].startswith("signal")
        # the link's statistics (JSON) just before the stop row
        assert rows[-2]["event"] == "link_stats" and json.loads(rows[-2]["detail"])["frames_sent"] >= 30
    finally:
        emu.stop()


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pentabot.cli", *args], capture_output=True, text=True, timeout=120)


def test_bad_inputs_are_refused_before_any_coil_is_energized(tmp_path):
    bad_cal = tmp_path / "cal.json"
    bad_cal.write_text("{not json")
    r = _cli("run", "--port", "/dev/null-port", "--camera", "0", "--calibration", str(bad_cal))
    assert r.returncode == 2 and "error:" in r.stderr and "Traceback" not in r.stderr
    r = _cli("run", "--port", "/dev/null-port", "--camera", "0")
    assert r.returncode == 2 and "--calibration" in r.stderr
    targets = tmp_path / "t.toml"
    targets.write_text("targets_m = [[0.0, 0.5]]\n")
    r = _cli("run", "--port", "/dev/null-port", "--camera", "sim", "--targets", str(targets))
    assert r.returncode == 2 and "outside the workspace" in r.stderr
    r = _cli("run", "--port", "/dev/nonexistent-port", "--camera", "sim", "--controller", "model")
    assert r.returncode == 4 and "no such serial port" in r.stderr  # exit 4: board or link unusable
    # the camera is checked before the board is touched: its error comes first
    from pentabot.host.calibration import calibrate_with_balls, save_calibration
    from pentabot.sil.sim_camera import SimCamera

    scn = load_scenario("2d")
    cal = save_calibration(calibrate_with_balls(SimCamera(scn), scn), tmp_path / "good.json")
    r = _cli(
        "run", "--port", "/dev/nonexistent-port", "--camera", str(tmp_path / "none.mp4"), "--calibration", str(cal)
    )
    assert r.returncode == 2 and "video file" in r.stderr and "serial" not in r.stderr
    r = _cli("run", "--port", "/dev/nonexistent-port", "--camera", "sim", "--policy", str(tmp_path / "none.onnx"))
    assert r.returncode == 2 and "policy" in r.stderr and "not found" in r.stderr


def test_plot_reads_a_log_and_writes_a_figure(scenario_2d, tmp_path):
    res = run_demo(scenario_2d, "pid", switches=1, dwell_s=1.0, log_path=tmp_path / "log.csv")
    r = _cli("plot", str(res.log_path), "--out", str(tmp_path / "fig.png"))
    assert r.returncode == 0, r.stderr
    assert "relative mean error x" in r.stdout
    assert (tmp_path / "fig.png").stat().st_size > 10_000


def test_closed_loop_3d_front_and_mirror_views():
    scn = load_scenario("3d")
    res = run_demo(scn, "model", switches=1, dwell_s=2.0, seed=1)
    assert res.loop.reason is StopReason.DONE, res.loop.message
    assert np.all(res.bench.metrics.rel_error < 0.05), res.bench.metrics.rel_error
    assert res.bench.metrics.success_rate == 1.0


@pytest.mark.avr
def test_closed_loop_through_the_real_avr_firmware_in_simavr(scenario_2d, build_target):
    build_target("avr")
    build_target("simavr")
    res = run_demo(scenario_2d, "model", firmware="simavr", switches=1, dwell_s=1.5)
    assert res.loop.reason is StopReason.DONE, res.loop.message
    assert np.all(res.bench.metrics.rel_error < 0.05), res.bench.metrics.rel_error
    assert res.final_applied is not None and not np.any(res.final_applied)


def test_closed_loop_with_the_shipped_2d_policy(scenario_2d):
    from pentabot.sil.demo import default_controller

    spec = default_controller("2d")
    assert spec.endswith("pentabot2d_smooth.onnx"), "a 2D policy ships in policies/"
    res = run_demo(scenario_2d, spec, switches=2, dwell_s=2.0, seed=5)
    assert res.loop.reason is StopReason.DONE, res.loop.message
    m = res.bench.metrics
    assert m.rel_error[0] <= 0.05 and m.rel_error[1] <= 0.0608, m.rel_error  # the paper's 2D accuracy
    assert m.success_rate == 1.0


def test_loop_hands_the_controller_the_holding_currents(scenario_2d):
    """Bumpless start: the host tells the controller the currents the (simulated) rig holds the
    ball with, so a baseline built on the nominal model starts with the load gain a weak rig needs."""
    from pentabot.model.controllers.model_based import ModelBasedController

    class Recording(ModelBasedController):
        scale_at_handover = None

        def handover(self, pos_m, current_a):
            super().handover(pos_m, current_a)
            self.scale_at_handover = self.adapter.scale

    weak = scenario_2d.with_overrides(coil_k_scale=scenario_2d.coil_k_scale * 0.8)
    ctl = Recording(scenario_2d)
    res = run_demo(scenario_2d, ctl, switches=1, dwell_s=0.5, seed=1, rig=weak)
    assert res.loop.reason is StopReason.DONE, res.loop.message
    assert ctl.scale_at_handover == pytest.approx(1.25, rel=0.03)


def test_a_1_ms_run_writes_its_mcap_twin_only_when_asked(tmp_path):
    emu = _start_emulator()
    try:
        for mcap, want_twin in (("auto", False), ("on", True)):
            log = tmp_path / mcap / "run.csv"
            r = _cli("run", "--port", emu.port, "--camera", "sim", "--controller", "model", "--period-ms", "1",
                     "--duration-s", "0.05", "--log", str(log), "--mcap", mcap)
            assert r.returncode == 0, r.stdout + r.stderr
            assert log.exists() and log.with_suffix(".mcap").exists() is want_twin
            assert ("pentabot log convert" in r.stdout) is not want_twin   # says how to make it afterwards
    finally:
        emu.stop()
