"""Telemetry logs of synthetic rigs, made by the host's real control loop.

The host's ControlLoop (pentabot.host.control_loop) runs unchanged, with the rig replaced
in-process: the world is the simulator's physics of the hidden rig (RigParams.scenario),
the camera is the simulator's state-level camera model (latency, noise; pentabot.sim.sensor)
and the board is a duty quantizer that answers every command with a protocol Telemetry
message of the applied duty counts, as the firmware does. So the log has the rig's format
(session.open_log) and goes through the same reader as a rig's. This path skips the rendered
camera, the vision pipeline and the firmware emulator of `pentabot demo` (~100x faster);
`pentabot demo --excite` makes the same kind of log through all of them.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from pentabot import protocol
from pentabot.host.control_loop import ControlLoop, LoopConfig, LoopResult, Measurement
from pentabot.host.session import open_log, schedule, telemetry_fields
from pentabot.ident.excite import ExcitationSpec, ExcitingController, hold_controller
from pentabot.ident.rig import RigParams
from pentabot.model.field import hold_currents
from pentabot.model.observation import ObservationBuilder
from pentabot.model.scenario import Scenario
from pentabot.sim.physics import BallPhysics
from pentabot.sim.sensor import CameraModel


DEFAULT_EXCITATION = ExcitationSpec()


class DutyBoard:
    """The board in-process: duties quantized to PWM counts, answered with a Telemetry message."""

    def __init__(self) -> None:
        self._msg = protocol.Telemetry()
        self.faults = 0

    def set_duties(self, duties5: np.ndarray) -> None:
        counts = np.clip(np.round(np.asarray(duties5, float) * protocol.PWM_TOP), -protocol.PWM_TOP, protocol.PWM_TOP)
        self._msg = protocol.Telemetry(applied=tuple(int(c) for c in counts))

    def latest_telemetry(self) -> protocol.Telemetry:
        return self._msg

    def applied_duty(self) -> np.ndarray:
        """Applied duties (5,) in [-1, 1]."""
        return np.asarray(self._msg.applied, float) / protocol.PWM_TOP

    def stop(self) -> None:
        self.set_duties(np.zeros(5))

    emergency_stop = stop


class PlantWorld:
    """The hidden rig: physics stepped with the board's applied duties, seen by a camera model."""

    def __init__(self, nominal: Scenario, params: RigParams, board: DutyBoard, start_m: np.ndarray, seed: int) -> None:
        ss = np.random.SeedSequence(seed)
        s_phys, s_cam = (int(s.generate_state(1)[0]) for s in ss.spawn(2))
        self.scenario = nominal
        self.board = board
        self.rig = rig = params.scenario(nominal)
        self.physics = BallPhysics(rig, 1, seed=s_phys)
        self.camera = CameraModel(rig, 1, seed=s_cam)
        # start held at rest: the coils carry the currents that hold this rig there
        hold, _ = hold_currents(start_m[None, :], rig)
        self.physics.reset(None, start_m[None, :], None, hold)
        self.camera.reset(None, start_m[None, :], 0.0)
        self.t_s = 0.0

    @property
    def true_pos_m(self) -> np.ndarray:
        return self.physics.pos_m[0].copy()

    def advance(self, period_s: float) -> None:
        duty = self.board.applied_duty()[: self.scenario.n_coils]
        self.physics.step(duty[None, :], period_s)
        self.t_s += period_s
        self.camera.observe(self.physics.pos_m, self.t_s)


class ModelCamera:
    """The loop's Vision: the camera model's latest measurement with its frame time."""

    def __init__(self, world: PlantWorld) -> None:
        self.world = world

    def measure(self) -> Measurement:
        cam = self.world.camera
        now = time.perf_counter()
        return Measurement(cam.pos_m[0].copy(), cam.estimator.vel[0].copy(), True, float(cam.frame_t_s[0]),
                           now, now, now)


def hold_targets(scn: Scenario, duration_s: float, seed: int, moves: int = 0) -> np.ndarray:
    """The reference of an identification run: the workspace centre, or `moves` random targets
    in the inner half of the workspace (a plain run's target switches), per control period."""
    n = int(round(duration_s / scn.control_period_s))
    centre = np.asarray(scn.workspace_center_m, float)
    if moves <= 0:
        return np.repeat(centre[None, :], n, axis=0)
    rng = np.random.default_rng(seed + 7)
    pts = centre + rng.uniform(-0.5, 0.5, (moves, scn.dim)) * np.asarray(scn.workspace_size_m) * 0.5
    return np.repeat(pts, int(np.ceil(n / moves)), axis=0)[:n]


def make_log(nominal: Scenario, params: RigParams, path: str | Path, duration_s: float = 30.0, seed: int = 0,
             excite: ExcitationSpec | None = DEFAULT_EXCITATION, controller: str = "model",
             moves: int = 0) -> LoopResult:
    """Run the host loop on the hidden rig `params` and write its telemetry log to `path`.

    The controller is built from the nominal scenario only (it does not know the rig), wrapped
    by the excitation (which brings the outer integrator that keeps the hold); with
    `excite=None` it is a plain run (target switches when `moves` > 0).
    """
    inner = hold_controller(nominal, controller)
    ctl = ExcitingController(inner, nominal, excite)
    ref = hold_targets(nominal, duration_s, seed, moves)
    board = DutyBoard()
    world = PlantWorld(nominal, params, board, ref[0], seed)
    meta = {"synthetic": True, "seed": seed, "excitation": ctl.spec.as_dict() if excite else None}
    log = open_log(path, nominal, ctl, ObservationBuilder(nominal).obs_dim, **meta)
    config = LoopConfig(period_s=nominal.control_period_s, duration_s=len(ref) * nominal.control_period_s,
                        realtime=False, lost_frames_limit=10**9, workspace_margin_m=0.05)
    with log:
        loop = ControlLoop(nominal, ModelCamera(world), ctl, board, schedule(ref, nominal.control_period_s), config,
                           log=log, world=world, telemetry_fields=telemetry_fields())
        return loop.run()
