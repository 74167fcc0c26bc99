"""The whole stack closed in software (the README's main job): simulator -> rendered camera
frames -> host vision -> controller -> real protocol -> firmware (emulator or the AVR image in
simavr) -> applied duties -> simulated coils -> ball.

Every piece but the physical rig is the real one: the same ControlLoop, vision pipeline,
BoardLink and firmware core as on a rig. Metrics are those of `pentabot bench control`.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from pentabot.errors import UsageError
from pentabot.host.control_loop import ControlLoop, LoopConfig, LoopResult

POLICY_DIR = Path(__file__).resolve().parents[1] / "policies"
SHIPPED = {"2d": "pentabot2d_ppo.onnx", "3d": "pentabot3d_sac.onnx", "transport": "pentabot2d_ppo.onnx"}


@dataclass
class DemoResult:
    """A demo run: the loop's result, the bench-style scores, the log path, the controller used."""

    loop: LoopResult
    bench: Any               # pentabot.sim.bench_control.BenchResult built from the loop's trace
    log_path: Path | None
    controller: str
    firmware: str


def default_controller(scenario_name: str) -> str:
    """The shipped policy for the scenario if there is one, else the model-based baseline."""
    name = SHIPPED.get(scenario_name)
    path = POLICY_DIR / name if name else None
    return str(path) if path is not None and path.is_file() else "model"


@contextlib.contextmanager
def firmware_board(kind: str, baud: int = 0) -> Iterator[tuple[str, Any]]:
    """Start the firmware ('emulator' or 'simavr'); yields (pty path, applied-duty source or None)."""
    if kind == "emulator":
        from pentabot.host.emulator import EmulatorProcess

        with EmulatorProcess(baud=baud) as emu:
            yield emu.port, (lambda: emu.applied_duties()[1])
    elif kind == "simavr":
        from pentabot.host.simavr import SimavrProcess

        with SimavrProcess() as sim:
            yield sim.port, None
    else:
        raise UsageError(f"unknown firmware {kind!r}: use 'emulator' or 'simavr'")


def run_demo(scenario: Any, controller_spec: str | None = None, firmware: str = "emulator", seed: int = 0,
             switches: int = 6, dwell_s: float = 3.0, period_s: float | None = None, log_path: str | Path | None = None,
             baud: int = 0, path_laps: float = 1.0) -> DemoResult:
    """Run the software-closed loop once and score it; the coils are off when it returns."""
    from pentabot.host.calibration import calibrate_with_balls
    from pentabot.host.camera import SimCamera
    from pentabot.host.estimator import VisionPipeline
    from pentabot.host.link import BoardLink
    from pentabot.host.session import open_log, schedule, score_trace, telemetry_fields
    from pentabot.host.sim_world import SimWorld
    from pentabot.sim.bench_control import reference
    from pentabot.sim.controllers.factory import make_controller
    from pentabot.sim.observation import ObservationBuilder

    scn = scenario
    if period_s is not None and period_s != scn.control_period_s:
        scn = scn.with_overrides(control_period_s=float(period_s))
    spec = controller_spec or default_controller(scn.name)
    controller = make_controller(spec, scn)
    _, ref, _, start_pos = reference(scn, seed, switches, dwell_s, path_laps)
    period = scn.control_period_s
    # Calibrate the simulated camera the way a user calibrates a rig (`pentabot calibrate`):
    # the ball shown at known positions, the mapping fitted from the detections.
    calibration = calibrate_with_balls(SimCamera(scn, seed=seed + 1), scn)
    obs_dim = ObservationBuilder(scn).obs_dim
    log = open_log(log_path, scn, controller, obs_dim, firmware=firmware, seed=seed,
                   calibration_rms_px=[v.rms_px for v in calibration.views]) if log_path else None
    try:
        with firmware_board(firmware, baud) as (port, duty_source), BoardLink(port) as link:
            last = {"duty": np.zeros(5)}

            def applied() -> np.ndarray:
                if duty_source is not None:
                    return duty_source()
                sample = link.latest_telemetry()
                return sample.applied_duty if sample is not None else last["duty"]

            world = SimWorld(scn, applied, start_pos_m=start_pos, seed=seed)
            camera = SimCamera.for_scenario(scn, seed=seed, state_fn=world.camera_state)
            vision = VisionPipeline(camera, calibration, scn)
            config = LoopConfig(period_s=period, duration_s=len(ref) * period, realtime=False, lockstep=True)
            loop = ControlLoop(scn, vision, controller, link, schedule(ref, period), config, log=log, world=world,
                               telemetry_fields=telemetry_fields())
            result = loop.run()
    finally:
        if log is not None:
            log.close()
    truth = result.true_pos_m if result.cycles else np.zeros((0, scn.dim))
    bench = score_trace(scn.name, scn.workspace_size_m, result.t_s, truth, result.pos_m, result.target_m,
                        result.duty, f"{controller.name} via {firmware}, rendered camera", seed=seed,
                        latency_frames=int(scn.camera.latency_frames), dwell_s=dwell_s)
    bench.wall_s = float(np.nansum(result.timings_s.get("total", [])))
    return DemoResult(loop=result, bench=bench, log_path=Path(log.path) if log else None, controller=spec,
                      firmware=firmware)
