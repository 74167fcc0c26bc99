"""The daemon's simulated rig (`--camera sim`): the simulator's ball and coils driven by the
duties the board reports it applied (the emulator or simavr behind a pty, like `pentabot run
--camera sim`), seen by the rendered camera, calibrated as a user calibrates a rig."""

from __future__ import annotations

from typing import Any

import numpy as np

from pentabot.daemon.rig import TappedCamera, open_board
from pentabot.host.calibration import calibrate_with_balls
from pentabot.host.camera import Frame
from pentabot.host.estimator import VisionPipeline
from pentabot.host.link import BoardLink
from pentabot.sil.sim_camera import SimCamera
from pentabot.sil.sim_world import SimWorld, reported_duties

SIM_WATCHDOG_MS = 500  # as `pentabot demo`: a loaded machine may pause the loop past a rig's 100 ms


class SimRig:
    """The simulated rig. Between runs the world stands still (the ball where the last run
    left it, or at the workspace centre); a run starts with the ball held there, as after a
    hand-off from a support."""

    simulated = True
    camera_spec = "sim"

    def __init__(self, scenario: Any, size: tuple[int, int], seed: int = 0, realtime: bool = True) -> None:
        self.scenario = scenario
        self.size = size
        self.seed = seed
        self.realtime = realtime
        self.calibration = calibrate_with_balls(SimCamera(scenario, seed=seed + 1, size=size), scenario)
        self.world: SimWorld | None = None
        self._runs = 0
        self._idle = TappedCamera(SimCamera(scenario, seed=seed + 2, size=size, state_fn=self._idle_state))
        self._idle.open()
        self._run_camera = TappedCamera(SimCamera.for_scenario(scenario, seed=seed + 3, size=size))
        self._run_vision = VisionPipeline(self._run_camera, self.calibration, scenario)

    def _idle_state(self) -> tuple[np.ndarray | None, float]:
        if self.world is None:
            return np.asarray(self.scenario.workspace_center_m, float), 0.0
        return self.world.camera_state()

    def open_link(self, port: str, baud: int, reconnect_s: float) -> BoardLink:
        link = open_board(port, baud, reconnect_s)
        link.configure(watchdog_timeout_ms=SIM_WATCHDOG_MS)
        return link

    def new_run(self, link: BoardLink) -> tuple[TappedCamera, VisionPipeline, Any]:
        start = np.asarray(self.scenario.workspace_center_m, float)
        if self.world is not None:
            pos = self.world.true_pos_m
            if np.all(pos > self.scenario.workspace_lo_m) and np.all(pos < self.scenario.workspace_hi_m):
                start = pos
        self._runs += 1
        self.world = SimWorld(self.scenario, reported_duties(link), start_pos_m=start, seed=self.seed + self._runs)
        # one camera and one vision pipeline for every run (a renderer is costly to make): the
        # camera looks at the new world, the pipeline forgets the last run's track
        self._run_camera.camera.state_fn = self.world.camera_state
        self._run_camera.open()
        self._run_vision.reset()
        return self._run_camera, self._run_vision, self.world

    def idle_frame(self) -> Frame:
        return self._idle.read()

    def close(self) -> None:
        self._idle.close()
        self._run_camera.close()
