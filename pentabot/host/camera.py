"""Camera sources: one interface (CameraSource), and a real camera through OpenCV (device,
video file, URL). The simulated rig's camera is pentabot.sil.sim_camera.SimCamera."""

from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from pentabot.errors import PentabotError, UsageError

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

    with contextlib.suppress(AttributeError):  # builds without the logging module
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)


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
            raise UsageError(f"{self.description} not found; give a device index, an existing file or a URL")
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
            cap = (
                cv2.VideoCapture(str(self.source), cv2.CAP_ANY, params)
                if params
                else cv2.VideoCapture(str(self.source))
            )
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

    def __enter__(self) -> OpenCvCamera:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def parse_size(text: str) -> tuple[int, int]:
    """'640x480' -> (640, 480), with a clear error."""
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise PentabotError(f"camera size must look like 640x480, got {text!r}") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise PentabotError(f"camera size {w}x{h} is out of range (16..8192 per side)")
    return w, h
