"""What the daemon drives: a rig's camera and calibration, and the board link, behind one
interface (Rig) so the service is the same for a real rig and the simulated one
(pentabot.daemon.sim_rig). This module is rig-facing: it imports nothing of the simulator.
"""

from __future__ import annotations

import threading
from typing import Any, Protocol

import numpy as np

from pentabot.host.calibration import Calibration
from pentabot.host.camera import Frame
from pentabot.host.estimator import VisionPipeline
from pentabot.host.link import BoardLink


class Rig(Protocol):
    """The daemon's view of the hardware (or of the simulated rig)."""

    scenario: Any
    calibration: Calibration
    camera_spec: str           # what --camera said ('0', a file, 'sim')
    simulated: bool            # True: the loop steps a simulated world (pentabot.sil)
    realtime: bool             # False: lock step as fast as the machine allows (sim only)

    def open_link(self, port: str, baud: int, reconnect_s: float) -> BoardLink:
        """Open and handshake the board (coils untouched)."""
        ...

    def new_run(self, link: BoardLink) -> tuple[TappedCamera, VisionPipeline, Any]:
        """(camera, vision, world or None) for one run; the rig owns and closes them."""
        ...

    def idle_frame(self) -> Frame:
        """A frame to show while no run owns the camera."""
        ...

    def close(self) -> None: ...


class TappedCamera:
    """A camera whose latest frame anyone may look at (the dashboard, the MCAP camera
    channel) while one reader (the control loop, or the idle monitor) reads it."""

    def __init__(self, camera: Any) -> None:
        self.camera = camera
        self.size = tuple(camera.size)
        self.latest: Frame | None = None
        self.frames = 0
        self._lock = threading.Lock()

    def open(self) -> None:
        self.camera.open()

    def read(self) -> Frame:
        with self._lock:
            frame = self.camera.read()
        if self.latest is None or frame.index != self.latest.index:
            self.frames += 1
        self.latest = frame
        return frame

    def close(self) -> None:
        self.camera.close()


def open_board(port: str, baud: int, reconnect_s: float) -> BoardLink:
    """Connect to the board and switch every coil off (zero duties: nothing latched)."""
    link = BoardLink(port, baud=baud, reconnect_timeout_s=reconnect_s)
    link.connect()
    link.stop()
    return link


class CameraRig:
    """A real rig: an OpenCV camera (device, file, URL) with its calibration file."""

    simulated = False
    realtime = True

    def __init__(self, scenario: Any, calibration: Calibration, camera_spec: str, size: tuple[int, int]) -> None:
        from pentabot.host.camera import OpenCvCamera

        self.scenario = scenario
        self.calibration = calibration
        self.camera_spec = camera_spec
        source: int | str = int(camera_spec) if camera_spec.isdigit() else camera_spec
        self.camera = TappedCamera(OpenCvCamera(source, size=size))
        self.camera.open()
        # checked before the board is touched: frames of the calibrated size, a ball found or not
        self.vision = VisionPipeline(self.camera, calibration, scenario)
        self.vision.measure()

    def open_link(self, port: str, baud: int, reconnect_s: float) -> BoardLink:
        return open_board(port, baud, reconnect_s)

    def new_run(self, link: BoardLink) -> tuple[TappedCamera, VisionPipeline, Any]:
        self.vision.reset()
        return self.camera, self.vision, None

    def idle_frame(self) -> Frame:
        return self.camera.read()

    def close(self) -> None:
        self.camera.close()


def workspace_outline_px(scenario: Any, calibration: Calibration) -> list[list[float]]:
    """The workspace's outline in the first camera view (pixels), for the dashboard overlay."""
    lo, hi = np.asarray(scenario.workspace_lo_m, float), np.asarray(scenario.workspace_hi_m, float)
    if int(scenario.dim) == 2:
        corners = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    else:  # the box's outline at mid height
        mid = (lo[2] + hi[2]) / 2
        corners = np.array([[lo[0], lo[1], mid], [hi[0], lo[1], mid], [hi[0], hi[1], mid], [lo[0], hi[1], mid]])
    return np.round(calibration.world_to_pixel(corners), 1).tolist()
