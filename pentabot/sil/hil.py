"""`pentabot hil`: wall-clock hardware-in-the-loop. Three processes, each on the wall clock:

  board   the firmware emulator behind a pty, at a real baud rate (bytes paced as a UART), or
          (--board simavr) the real AVR image in simavr paced to the wall clock (hil_simavr);
  world   pentabot.sil.hil_world: the ball, its coils at the duties the board applies, and a
          camera publishing frames in shared memory at its frame rate and latency;
  host    an unchanged `pentabot run --port PTY --camera shm:FRAMES --calibration FILE`, exactly
          as on a rig (its camera is the shared frame buffer, its board the pty).
Nothing waits for anything else: a host that is late misses its deadline, as on a rig.
Afterwards the figures come from what each recorded (pentabot.sil.hil_report).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import select
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pentabot.errors import PentabotError
from pentabot.sil.hil_report import HilReport, analyze
from pentabot.sil.steal_monitor import StealMonitor


# SCHED_FIFO priorities with --realtime: the board (hardware on a rig) above the world (physics
# never waits on a rig) above the host (`run --realtime`'s default)
BOARD_PRIORITY, WORLD_PRIORITY = 70, 60


@dataclass
class HilSettings:
    """One HIL run."""

    scenario: str = "2d"
    period_ms: float | None = None     # default: the scenario's
    fps: float | None = None           # default: one frame per control period
    latency_ms: float | None = None    # exposure -> delivery; default: the scenario's latency in frames
    size: tuple[int, int] = (640, 480)
    duration_s: float = 10.0
    baud: int = 1_000_000
    controller: str | None = None      # pid, model or POLICY.onnx; default: shipped policy at its period, else model
    realtime: bool = False             # `run --realtime` and a real-time world
    busy: int = 0                      # CPU-bound processes beside the loop (a training-like load)
    out: Path = Path("out/hil")
    seed: int = 0
    board: str = "emulator"            # or "simavr": the real AVR image (pentabot.sil.hil_simavr)
    spin_us: float = 0.0               # the host's `run --spin-us`


def _open_board(s: HilSettings, tmp_root: Path | None = None):
    """The board process: the firmware emulator, or the AVR image in simavr (same interface).
    `tmp_root`: where the emulator keeps its duty log (in memory: the world reads it every tick,
    and a file on a busy disk stalled a reader here for seconds)."""
    if s.board == "simavr":
        from pentabot.sil.hil_simavr import SimavrBoard

        return SimavrBoard(s.baud)
    from pentabot.firmware.emulator import EmulatorProcess

    return EmulatorProcess(baud=s.baud, tmp_root=tmp_root)


def _busy_worker(stop: Any, seed: int) -> None:
    """A training-like load: dense float32 matrix products, as a policy update does, until stopped."""
    rng = np.random.default_rng(seed)
    a = rng.standard_normal((256, 256), dtype=np.float32)
    while not stop.is_set():
        for _ in range(20):
            a = np.tanh(a @ a.T * 0.01)


def _board_realtime(emu, cpu: int | None, priority: int = BOARD_PRIORITY) -> str:
    """SCHED_FIFO for the emulator process (all its threads), above the world and the host, on
    the world's CPU: the host's CPU stays the host's, as on a rig where the board is apart."""
    pid = emu._proc.pid
    try:
        for tid in os.listdir(f"/proc/{pid}/task"):
            if cpu is not None:
                os.sched_setaffinity(int(tid), {cpu})
            os.sched_setscheduler(int(tid), os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError) as exc:
        return f"board realtime: SCHED_FIFO {priority} refused ({exc})"
    where = f" on CPU {cpu}" if cpu is not None else ""
    return f"board realtime: emulator on SCHED_FIFO priority {priority}{where}"


def _board_normal(emu) -> None:
    """Back to the normal scheduler for the emulator (all its threads)."""
    pid = emu._proc.pid
    try:
        for tid in os.listdir(f"/proc/{pid}/task"):
            os.sched_setscheduler(int(tid), os.SCHED_OTHER, os.sched_param(0))
    except OSError:
        pass   # it exited already


def _wait_line(proc: subprocess.Popen, want: str, timeout_s: float, what: str, err_path: Path | None = None) -> None:
    assert proc.stdout is not None
    deadline = time.monotonic() + timeout_s
    buf = b""
    fd = proc.stdout.fileno()
    while time.monotonic() < deadline:
        ready, _, _ = select.select([fd], [], [], 0.05)
        if ready:
            chunk = os.read(fd, 256)
            if not chunk:
                break
            buf += chunk
            if want.encode() in buf:
                return
        if proc.poll() is not None:
            break
    err = ""
    if proc.poll() is not None:
        if err_path is not None and err_path.exists():
            err = err_path.read_text(errors="replace")[-800:]
        elif proc.stderr:
            err = proc.stderr.read().decode(errors="replace")[-800:]
    raise PentabotError(f"the {what} did not start within {timeout_s:g} s: {buf.decode(errors='replace')!r} {err}")


def run_hil(s: HilSettings, echo: bool = True) -> HilReport:
    """Run one HIL session and return its figures (also written to OUT/report.json)."""
    from pentabot.firmware.emulator import PWM_TOP
    from pentabot.host.calibration import calibrate_with_balls, save_calibration
    from pentabot.host.shm_camera import notify_path
    from pentabot.model.controllers.factory import make_controller
    from pentabot.model.scenario import at_period, load_scenario
    from pentabot.sil.demo import default_controller
    from pentabot.sil.sim_camera import SimCamera

    scenario = load_scenario(s.scenario)
    period_s = s.period_ms * 1e-3 if s.period_ms else float(scenario.control_period_s)
    scenario = at_period(scenario, period_s, s.fps, s.latency_ms)
    fps = float(scenario.camera.fps)
    latency_ms = s.latency_ms if s.latency_ms is not None else 1e3 * scenario.camera.latency_frames / fps
    spec = s.controller
    if spec is None:
        spec = default_controller(scenario.name, period_s)
    make_controller(spec, scenario)   # a bad policy is refused now, before anything is started
    out = Path(s.out)
    out.mkdir(parents=True, exist_ok=True)
    scenario_file = str(scenario.save(out / "scenario.toml", header=f"the rig of this HIL run ({s.scenario}, "
                                      f"{period_s * 1e3:g} ms, {fps:g} fps, {latency_ms:g} ms camera latency)"))
    calib = save_calibration(calibrate_with_balls(SimCamera(scenario, seed=s.seed + 1, size=s.size), scenario),
                             out / "calibration.json")
    who = ["--controller", spec] if spec in ("pid", "model") else ["--policy", spec]
    shm_dir = Path("/dev/shm") if Path("/dev/shm").is_dir() else Path(tempfile.gettempdir())
    frames = shm_dir / f"pentabot-hil-{os.getpid()}"
    record = out / "world.npz"
    log = out / "telemetry.csv"
    width, height = s.size
    stop_busy = mp.get_context("spawn").Event() if s.busy else None
    busy = [mp.get_context("spawn").Process(target=_busy_worker, args=(stop_busy, i), daemon=True)
            for i in range(s.busy)]
    for b in busy:
        b.start()
    board = _open_board(s, shm_dir)
    world = host = world_log = steal = None
    report_lines: list[str] = []
    try:
        with board as emu:
            epoch = emu.epoch_monotonic_s()
            cpus = sorted(os.sched_getaffinity(0))
            # the host takes the last CPU (run --realtime's default), the world and the board another
            side_cpu = cpus[0] if len(cpus) > 1 else None
            if s.realtime:
                # on a rig the board is its own hardware: here it must not wait for the host's CPU
                report_lines.append(_board_realtime(emu, side_cpu))
            world_cmd = [sys.executable, "-m", "pentabot.sil.hil_world", "--scenario", scenario_file,
                         "--frames", str(frames), "--duty-log", str(emu.duty_log_path), "--epoch-s", repr(epoch),
                         "--fps", f"{fps:g}",
                         "--latency-ms", f"{latency_ms:g}", "--size", f"{width}x{height}", "--record", str(record),
                         "--seed", str(s.seed)]
            if s.realtime:
                world_cmd += ["--realtime", "--rt-priority", str(WORLD_PRIORITY)]
                if side_cpu is not None:
                    world_cmd += ["--cpu", str(side_cpu)]
            # its stderr into a file: a pipe nobody reads once the run is under way would, once
            # full, block the world in the middle of a tick
            world_log = open(out / "world.log", "wb")   # noqa: SIM115 (closed in the finally below)
            world = subprocess.Popen(world_cmd, stdout=subprocess.PIPE, stderr=world_log)
            _wait_line(world, "ready", 30.0, "HIL world", out / "world.log")
            run_cmd = [sys.executable, "-m", "pentabot.cli", "run", "--port", emu.port, "--baud", str(s.baud),
                       "--camera", f"shm:{frames}", "--camera-size", f"{width}x{height}", "--calibration", str(calib),
                       "--scenario", scenario_file, "--duration-s", f"{s.duration_s:g}", "--log", str(log), *who]
            if s.realtime:
                run_cmd.append("--realtime")
            if s.spin_us:
                run_cmd += ["--spin-us", f"{s.spin_us:g}"]
            with open(out / "run.log", "w") as run_log:
                steal = StealMonitor().start()
                host = subprocess.Popen(run_cmd, stdout=run_log, stderr=subprocess.STDOUT)
                try:
                    host.wait(timeout=s.duration_s + 120)
                finally:
                    steal.stop()
            if s.realtime:
                # with its pty closed the emulator's loop no longer sleeps: at SCHED_FIFO it would
                # starve the world on their shared CPU, which then could not even stop
                _board_normal(emu)
            world.terminate()
            world.wait(timeout=20)
            t_rel, duty = emu.duty_history()
    finally:
        if world_log is not None:
            world_log.close()
        for p in (host, world):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
        if stop_busy is not None:
            stop_busy.set()
        for b in busy:
            b.join(timeout=5)
        frames.unlink(missing_ok=True)
        notify_path(frames).unlink(missing_ok=True)
    world_err = (out / "world.log").read_text(errors="replace") if (out / "world.log").exists() else ""
    run_text = (out / "run.log").read_text()
    if echo:
        print(run_text, end="")
    if not log.exists():
        code = host.returncode if host is not None else "none"
        raise PentabotError(f"`pentabot run` wrote no log (exit {code}): {run_text[-800:]}")
    if not record.exists():
        raise PentabotError(f"the HIL world wrote no record: {world_err[-800:]}")
    rec = dict(np.load(record))
    counts = np.rint(duty * PWM_TOP).astype(int)
    # the board's own record, on the host's clock, for a later look (analyze() takes it as is)
    np.savetxt(out / "board_duties.csv", np.column_stack([t_rel + epoch, counts]), delimiter=",",
               fmt=["%.6f"] + ["%d"] * 5, header="t_monotonic_s,d0,d1,d2,d3,d4", comments="")
    report = analyze(log, rec, t_rel + epoch, counts, period_s, int(scenario.n_coils), PWM_TOP,
                     steal=steal.samples() if steal is not None and steal.available else None)
    report.notes += report_lines
    speed = getattr(board, "speed", None)
    if speed is not None:
        report.notes.append(speed())
    verdict = getattr(board, "behind_verdict", None)
    if verdict is not None:
        # a simulated board that fell behind the wall clock: its stop is not the host's
        report.stop, notes = verdict(report.stop, report.last_command_s - epoch)
        report.notes += notes
    report.notes += [line for line in run_text.splitlines() if line.startswith("realtime:")]
    report.notes += [line for line in world_err.splitlines() if line.startswith("world realtime:")]
    if s.busy:
        report.notes.append(f"{s.busy} CPU-bound load processes ran beside the loop")
    if s.spin_us:
        report.notes.append(f"host run --spin-us {s.spin_us:g}: it polled for each frame from {s.spin_us:g} us before")
    report.notes.append(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at the end")
    report.save(out / "report.json")
    return report
