"""The whole stack closed in software (the README's main job): simulator -> rendered camera
frames -> host vision -> controller -> real protocol -> firmware (emulator or the AVR image in
simavr) -> applied duties -> simulated coils -> ball.

Every piece but the physical rig is the real one: the same ControlLoop, vision pipeline,
BoardLink and firmware core as on a rig. Metrics are those of `pentabot bench control`.
Faults can be injected (`inject=`) to watch each safe-stop path end with the coils off.
"""

from __future__ import annotations

import contextlib
import os
import signal
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from collections.abc import Iterator

import numpy as np

from pentabot.errors import UsageError
from pentabot.host.control_loop import LOCKSTEP_WATCHDOG_MS, ControlLoop, LoopConfig, LoopResult
from pentabot.model.controller import Controller

# shipped policy files per scenario, in order of preference (transport uses a 2D policy: the
# payload is never seen in training, as in the paper).
# 3D: the adaptive policy (trained with its load gain in the loop) is the most accurate on the
# nominal bench and passes more robustness cells than the robust one (see their cards); the robust
# policy reaches 20/20 on the nominal bench (pentabot3d_ppo 18/20) and survives off-nominal plants
# (pentabot3d_sac, its SAC fine-tune, holds it without improving on it: docs/experiments/sac3d.md);
# 2D and transport: the smooth policy (trained with its load gain in the loop and a cost on duty
# changes while holding): on the robustness bench it beats the PID baseline on the nominal plant,
# passes 22 of 23 cells and carries the 1 g payload it never saw (the paper's claim) with its
# adaptive load gain; the nominal pentabot2d_ppo drops the ball at k -20 % and drops the payload.
# A policy is only chosen at the control period it was trained at (pentabot2d_1ms: 1 ms, for
# `pentabot hil --period-ms 1`); at a period no shipped policy has, the model-based baseline.
SHIPPED = {"2d": ("pentabot2d_smooth.onnx", "pentabot2d_ppo.onnx", "pentabot2d_1ms.onnx"),
           "3d": ("pentabot3d_adaptive.onnx", "pentabot3d_robust.onnx", "pentabot3d_ppo.onnx", "pentabot3d_sac.onnx"),
           "transport": ("pentabot2d_smooth.onnx", "pentabot2d_robust.onnx", "pentabot2d_1ms.onnx")}

# fault -> what happens at inject_at_s (and the stop reason it must lead to)
FAULTS = {
    "ball-lost": "the ball disappears from the camera's view (ball_lost)",
    "fall": "the controller outputs zero and the box has no floor: the ball drops (out_of_workspace)",
    "nan": "the controller returns NaN (policy_nan)",
    "stall": "the firmware's main loop hangs past its watchdog timeout (firmware_fault; emulator only)",
    "unplug": "the board disappears: the emulator process is killed (serial_error; emulator only)",
    "sigterm": "the host receives SIGTERM (signal)",
}


@dataclass
class DemoResult:
    """A demo run: the loop's result, the bench-style scores, the log path, what was used, and
    the duties the firmware applied after the loop ended (all zero: coils off)."""

    loop: LoopResult
    bench: Any               # pentabot.model.results.BenchResult built from the loop's trace
    log_path: Path | None
    controller: str
    firmware: str
    final_applied: np.ndarray | None


def default_controller(scenario_name: str, period_s: float = 0.01) -> str:
    """The shipped policy for the scenario trained at `period_s` if there is one, else the model-based baseline."""
    from pentabot.model.scenario import same_timing
    from pentabot.policies import find_shipped, policy_metadata

    for name in SHIPPED.get(scenario_name, ()):
        path = find_shipped(name)
        if path is None:
            continue
        if same_timing(float(policy_metadata(path).get("pentabot.control_period_s", "nan")), period_s):
            return str(path)
    return "model"


@contextlib.contextmanager
def firmware_board(kind: str, baud: int = 0) -> Iterator[tuple[str, Any]]:
    """Start the firmware ('emulator' or 'simavr'); yields (pty path, its process object)."""
    if kind == "emulator":
        from pentabot.firmware.emulator import EmulatorProcess

        with EmulatorProcess(baud=baud) as emu:
            yield emu.port, emu
    elif kind == "simavr":
        from pentabot.firmware.simavr import SimavrProcess

        with SimavrProcess() as sim:
            assert sim.port is not None  # set by start()
            yield sim.port, sim
    else:
        raise UsageError(f"unknown firmware {kind!r}: use 'emulator' or 'simavr'")


class _Injected:
    """Wraps a controller; after `at_s` it answers NaN or zero (fault injection)."""

    def __init__(self, inner: Any, mode: str, at_s: float) -> None:
        self.inner, self.mode, self.at_s = inner, mode, at_s
        self.name = inner.name

    def reset(self) -> None:
        self.inner.reset()

    def act(self, inp: Any) -> np.ndarray:
        out = np.asarray(self.inner.act(inp), float)
        if inp.t_s >= self.at_s:
            return np.full_like(out, np.nan) if self.mode == "nan" else np.zeros_like(out)
        return out


def _emulator_duties(board: Any) -> Any:
    """The emulated H-bridges' duties; all zero once the emulator is gone (an unplugged board
    drives nothing), so the simulated ball falls instead of the loop crashing."""

    def applied() -> np.ndarray:
        from pentabot.firmware.emulator import EmulatorError

        try:
            return board.applied_duties()[1]
        except (EmulatorError, OSError):
            if board.running:
                raise
            return np.zeros(5)

    return applied


def run_demo(scenario: Any, controller_spec: str | Controller | None = None, firmware: str = "emulator", seed: int = 0,
             switches: int = 6, dwell_s: float = 3.0, period_s: float | None = None, log_path: str | Path | None = None,
             baud: int = 0, path_laps: float = 1.0, inject: str | None = None, inject_at_s: float = 1.0,
             watchdog_ms: int = LOCKSTEP_WATCHDOG_MS, rig: Any = None) -> DemoResult:
    """Run the software-closed loop once and score it; the coils are off when it returns.

    The simulated world advances in lock step with the loop, which on a slow or busy machine
    runs slower than real time while the firmware's watchdog counts wall time: hence a longer
    communication watchdog than a rig's 100 ms default (`watchdog_ms`). `rig`: a scenario the
    simulated ball, coils and camera follow instead of `scenario` (which the controller and the
    vision know), e.g. a rig with other field gains to identify.
    """
    from pentabot.host.calibration import calibrate_with_balls
    from pentabot.sil.sim_camera import SimCamera
    from pentabot.host.estimator import VisionPipeline
    from pentabot.host.link import BoardLink
    from pentabot.host.session import open_log, schedule, score_trace, telemetry_fields
    from pentabot.sil.sim_world import SimWorld, reported_duties
    from pentabot.sim.closed_loop import reference
    from pentabot.model.controllers.factory import make_controller
    from pentabot.model.observation import ObservationBuilder
    from pentabot.model.scenario import at_period, same_timing

    if inject is not None and inject not in FAULTS:
        raise UsageError(f"unknown fault {inject!r}; choose one of: {', '.join(FAULTS)}")
    if inject in ("stall", "unplug") and firmware != "emulator":
        raise UsageError(f"--inject {inject} needs --firmware emulator")
    scn = scenario
    if period_s is not None and not same_timing(period_s, scn.control_period_s):
        # as `pentabot hil` runs it: a camera frame per period, the same latency in frames
        scn = at_period(scn, period_s)
    if inject == "fall":
        scn = scn.with_overrides(walls=False)
    spec = controller_spec or default_controller(scn.name, scn.control_period_s)
    controller = make_controller(spec, scn) if isinstance(spec, str) else spec
    if inject in ("nan", "fall"):
        controller = _Injected(controller, inject, inject_at_s)
    _, ref, _, start_pos = reference(scn, seed, switches, dwell_s, path_laps)
    period = scn.control_period_s
    # Calibrate the simulated camera the way a user calibrates a rig (`pentabot calibrate`):
    # the ball shown at known positions, the mapping fitted from the detections.
    calibration = calibrate_with_balls(SimCamera(scn, seed=seed + 1), scn)
    obs_dim = ObservationBuilder(scn).obs_dim
    log = open_log(log_path, scn, controller, obs_dim, firmware=firmware, seed=seed, inject=inject,
                   calibration_rms_px=[v.rms_px for v in calibration.views]) if log_path else None
    final_applied = None
    try:
        with firmware_board(firmware, baud) as (port, board), BoardLink(port, reconnect_timeout_s=0.5) as link:
            link.configure(watchdog_timeout_ms=watchdog_ms)
            # the emulated H-bridges' registers; simavr: what the AVR reports it applied
            applied = _emulator_duties(board) if firmware == "emulator" else reported_duties(link)

            world = SimWorld(rig if rig is not None else scn, applied, start_pos_m=start_pos, seed=seed)
            hidden = {"on": False}

            def camera_state() -> tuple[np.ndarray | None, float]:
                pos, t = world.camera_state()
                return (None if hidden["on"] else pos), t

            camera = SimCamera.for_scenario(rig if rig is not None else scn, seed=seed, state_fn=camera_state)
            vision = VisionPipeline(camera, calibration, scn, controller=controller)
            fired = {"done": False}

            def on_cycle(k: int, t_s: float) -> None:
                if inject is None or fired["done"] or t_s < inject_at_s:
                    return
                fired["done"] = inject not in ("ball-lost",)
                if inject == "ball-lost":
                    hidden["on"] = True
                elif inject == "stall":
                    board.stall(watchdog_ms + 300)
                elif inject == "unplug":
                    board.stop()
                elif inject == "sigterm":
                    os.kill(os.getpid(), signal.SIGTERM)

            config = LoopConfig(period_s=period, duration_s=len(ref) * period, realtime=False, lockstep=True,
                                handover_duty=world.hold_duty)
            loop = ControlLoop(scn, vision, controller, link, schedule(ref, period), config, log=log, world=world,
                               telemetry_fields=telemetry_fields(), on_cycle=on_cycle)
            result = loop.run()
            if inject != "unplug":
                try:
                    final_applied = applied()
                except Exception:
                    final_applied = None
            elif not board.running:  # the board is gone: nothing drives the emulated coils
                final_applied = np.zeros(5)
    finally:
        if log is not None:
            log.close()
    truth = result.true_pos_m if result.cycles else np.zeros((0, scn.dim))
    bench = score_trace(scn.name, scn.workspace_size_m, result.t_s, truth, result.pos_m, result.target_m,
                        result.duty, f"{controller.name} via {firmware}, rendered camera", seed=seed,
                        latency_frames=int(scn.camera.latency_frames), dwell_s=dwell_s)
    bench.wall_s = float(np.nansum(result.timings_s.get("total", [])))
    return DemoResult(loop=result, bench=bench, log_path=Path(log.path) if log else None,
                      controller=spec if isinstance(spec, str) else controller.name, firmware=firmware,
                      final_applied=final_applied)
