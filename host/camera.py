"""Camera sources: one interface, a real camera through OpenCV (device, video file, URL) and the
simulated camera that renders the simulator's ball (host/render_camera.py)."""

from __future__ import annotations

import collections
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Protocol

import numpy as np

from pentabot.errors import PentabotError

DEFAULT_SIZE = (640, 480)


@dataclass
class Frame:
    """One image with its capture time stamp.

    image: (H, W, 3) BGR uint8. t_capture_s: when it was exposed (sim time for SimCamera, the
    video's own clock for a file, time.perf_counter() for a live camera). truth_m: the ball's
    true position (D,) when the frame is simulated (None when there was no ball, or on a rig).
    """

    image: np.ndarray
    t_capture_s: float
    index: int
    truth_m: np.ndarray | None = None


class CameraSource(Protocol):
    """What the host's vision reads frames from."""

    size: tuple[int, int]   # (width, height) in pixels

    def open(self) -> None: ...
    def read(self) -> Frame: ...
    def close(self) -> None: ...


def check_frame_size(image: np.ndarray, size: tuple[int, int], what: str) -> np.ndarray:
    """Return `image` as (H, W, 3) BGR uint8, or raise a PentabotError naming both sizes."""
    if image.ndim == 2:
        import cv2

        image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    h, w = image.shape[:2]
    if (w, h) != tuple(size) or image.shape[2] != 3:
        raise PentabotError(
            f"{what} gives {w}x{h} frames with {image.shape[2]} channels, expected {size[0]}x{size[1]} BGR; "
            "set the camera to that size or pass --camera-size WxH (and calibrate at that size)"
        )
    if image.dtype != np.uint8:
        raise PentabotError(f"{what} gives {image.dtype} pixels, expected 8-bit (uint8)")
    return image


def _quiet_opencv() -> None:
    """Silence OpenCV's own warnings on a failed open: our error message says what to do."""
    import cv2

    try:
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
    except AttributeError:  # builds without the logging module
        pass


class OpenCvCamera:
    """A real camera through cv2.VideoCapture: a device index, a video file or a stream URL.

    A file plays once (or loops with loop=True); its frames are stamped with the video's clock.
    """

    def __init__(self, source: int | str, size: tuple[int, int] = DEFAULT_SIZE, loop: bool = False,
                 timeout_s: float = 2.0) -> None:
        if isinstance(source, str) and source.strip().isdigit():
            source = int(source)
        self.source = source
        self.size = (int(size[0]), int(size[1]))
        self.loop = loop
        self.timeout_s = timeout_s
        self._cap: Any = None
        self._index = 0
        self._is_file = isinstance(source, str) and "://" not in source
        self._fps = 0.0

    @property
    def description(self) -> str:
        if isinstance(self.source, int):
            return f"camera device {self.source}"
        return f"video file {self.source}" if self._is_file else f"camera stream {self.source}"

    def open(self) -> None:
        """Open the source; raises PentabotError when it is missing or cannot be decoded."""
        import cv2

        _quiet_opencv()
        if self._is_file and not Path(str(self.source)).is_file():
            raise PentabotError(f"{self.description} not found; give a device index, an existing file or a URL")
        if isinstance(self.source, int):
            cap = cv2.VideoCapture(self.source)
            if cap.isOpened():
                cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.size[0])
                cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.size[1])
        else:
            ms = int(self.timeout_s * 1000)
            params = []
            for name in ("CAP_PROP_OPEN_TIMEOUT_MSEC", "CAP_PROP_READ_TIMEOUT_MSEC"):
                if hasattr(cv2, name):
                    params += [getattr(cv2, name), ms]
            cap = cv2.VideoCapture(str(self.source), cv2.CAP_ANY, params) if params else cv2.VideoCapture(str(self.source))
        if not cap.isOpened():
            cap.release()
            if isinstance(self.source, int):
                hint = "no such device or it is busy; list the devices with `ls /dev/video*`"
            elif self._is_file:
                hint = "not a video OpenCV can decode; try an .avi (MJPG) or .mp4 file"
            else:
                hint = "check the URL and that the stream is up"
            raise PentabotError(f"{self.description} cannot be opened: {hint}")
        self._cap = cap
        self._fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self._index = 0

    def read(self) -> Frame:
        """The next frame; raises PentabotError when the source gives none or the wrong size."""
        import cv2

        if self._cap is None:
            raise PentabotError(f"{self.description} is not open; call open() first")
        ok, img = self._cap.read()
        if not ok and self._is_file and self.loop and self._index > 0:
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ok, img = self._cap.read()
        if not ok or img is None:
            end = " (end of the file)" if self._is_file and self._index > 0 else ""
            raise PentabotError(f"{self.description} gave no frame{end}; check that it is connected and not in use")
        if self._is_file:
            t = self._index / self._fps if self._fps > 0 else float(self._cap.get(cv2.CAP_PROP_POS_MSEC)) / 1000.0
        else:
            t = time.perf_counter()
        img = check_frame_size(img, self.size, self.description)
        frame = Frame(img, t, self._index)
        self._index += 1
        return frame

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def __enter__(self) -> "OpenCvCamera":
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SimCamera:
    """The simulated rig's camera: renders the ball at the simulator's true position.

    `grab(pos_m, t_s)` exposes a frame of the ball at `pos_m` (D,) (None: no ball in view) at
    sim time t_s. With `fps` set, a new exposure happens only once per 1/fps of sim time (in
    between, grab returns the last delivered frame again, same index: the control loop may run
    faster than the camera). With latency_frames = k, the frame delivered is the one exposed k
    exposures earlier (stamped with its exposure time), as a real camera delivers frames late.
    `read()` grabs the state from `state_fn()` -> (pos_m, t_s), so SimCamera is a CameraSource
    too. `SimCamera.for_scenario` takes fps and latency from the scenario's camera settings.
    """

    def __init__(self, scenario: Any, seed: int = 0, noise: float = 3.0, blur: float = 0.8,
                 lighting: float = 1.0, lighting_gradient: float = 0.15, bright_ball: bool = False,
                 size: tuple[int, int] = DEFAULT_SIZE, latency_frames: int = 0, fps: float | None = None,
                 state_fn: Callable[[], tuple[np.ndarray | None, float]] | None = None) -> None:
        from pentabot.host.render_camera import RenderSettings, Renderer, rig_geometry

        for name, val in (("noise", noise), ("blur", blur)):
            if not np.isfinite(val) or val < 0:
                raise PentabotError(f"SimCamera {name} must be a finite number >= 0, got {val!r}")
        if not np.isfinite(lighting) or lighting <= 0:
            raise PentabotError(f"SimCamera lighting must be > 0, got {lighting!r}")
        if latency_frames < 0:
            raise PentabotError(f"SimCamera latency_frames must be >= 0, got {latency_frames}")
        if fps is not None and not (np.isfinite(fps) and fps > 0):
            raise PentabotError(f"SimCamera fps must be > 0 (or None: a frame per grab), got {fps!r}")
        self.fps = fps
        self.scenario = scenario
        self.size = (int(size[0]), int(size[1]))
        self.geometry = rig_geometry(scenario, self.size)
        self.settings = RenderSettings(noise=noise, blur=blur, lighting=lighting,
                                       lighting_gradient=lighting_gradient, bright_ball=bright_ball)
        self.rng = np.random.default_rng(seed)
        self.renderer = Renderer(self.geometry, self.settings, self.rng)
        self.latency_frames = int(latency_frames)
        self.state_fn = state_fn
        self._pending: collections.deque[Frame] = collections.deque()
        self._index = 0
        self._next_exposure_s = -np.inf
        self._delivered: Frame | None = None

    @classmethod
    def for_scenario(cls, scenario: Any, seed: int = 0, **kw: Any) -> "SimCamera":
        """A SimCamera with the scenario's frame rate and latency (its `camera` settings)."""
        cam = scenario.camera
        kw.setdefault("fps", float(cam.fps))
        kw.setdefault("latency_frames", int(cam.latency_frames))
        return cls(scenario, seed=seed, **kw)

    def open(self) -> None:
        self._pending.clear()
        self._next_exposure_s = -np.inf
        self._delivered = None

    def close(self) -> None:
        self._pending.clear()

    def grab(self, pos_m: np.ndarray | None, t_s: float) -> Frame:
        """Expose a frame of the ball at pos_m at time t_s (if one is due); return the frame
        delivered now."""
        truth = None if pos_m is None else np.array(pos_m, dtype=float)
        if truth is not None and truth.shape != (self.geometry.dim,):
            raise PentabotError(f"SimCamera.grab: position must have shape ({self.geometry.dim},), got {truth.shape}")
        if self._delivered is not None and t_s < self._next_exposure_s:
            return self._delivered
        if self.fps is not None:
            period = 1.0 / self.fps
            # exposures on the camera's own clock: multiples of the frame period
            self._next_exposure_s = (np.floor(t_s / period + 1e-6) + 1.0) * period - 1e-9
        frame = Frame(self.renderer.render(truth), float(t_s), self._index, truth)
        self._index += 1
        if self.latency_frames == 0:
            self._delivered = frame
            return frame
        self._pending.append(frame)
        if len(self._pending) <= self.latency_frames:
            self._delivered = self._pending[0]   # until the pipe fills, the first frame repeats
        else:
            self._delivered = self._pending.popleft()
        return self._delivered

    def read(self) -> Frame:
        if self.state_fn is None:
            raise PentabotError("SimCamera.read() needs a state: pass state_fn=..., or call grab(pos_m, t_s)")
        pos, t = self.state_fn()
        return self.grab(pos, t)

    def render_marker(self, points_m: np.ndarray, dot_radius_m: float) -> np.ndarray:
        """An image of a printed circle-grid marker in the plane of motion (calibration)."""
        return self.renderer.render_marker(points_m, dot_radius_m)

    def __enter__(self) -> "SimCamera":
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_camera(spec: str, scenario: Any = None, size: tuple[int, int] = DEFAULT_SIZE, seed: int = 0,
                **sim_kw: Any) -> CameraSource:
    """A camera from a command-line spec: 'sim', a device index ('0'), a video file or a URL."""
    if spec == "sim":
        if scenario is None:
            raise PentabotError("--camera sim needs a scenario (--scenario 2d|3d)")
        return SimCamera(scenario, seed=seed, size=size, **sim_kw)
    return OpenCvCamera(spec, size=size)


def parse_size(text: str) -> tuple[int, int]:
    """'640x480' -> (640, 480), with a clear error."""
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise PentabotError(f"camera size must look like 640x480, got {text!r}") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise PentabotError(f"camera size {w}x{h} is out of range (16..8192 per side)")
    return w, h
