"""Camera sources: one interface (CameraSource), and a real camera through OpenCV (device,
video file, URL) read by a grabber thread into a one-frame buffer. Frames published in shared
memory by another process are pentabot.host.shm_camera; the simulated rig's camera is
pentabot.sil.sim_camera.SimCamera."""

from __future__ import annotations

import contextlib
import threading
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


class _LatestFrame:
    """A one-frame buffer between a grabber thread and the reader: the newest frame replaces
    the last, so the control loop never works through a queue of old frames."""

    def __init__(self) -> None:
        self._cv = threading.Condition()
        self._frame: Frame | None = None
        self._error: str | None = None
        self._taken = True
        self.dropped = 0   # frames replaced before anyone read them

    def put(self, frame: Frame) -> None:
        with self._cv:
            if self._frame is not None and not self._taken:
                self.dropped += 1
            self._frame, self._taken = frame, False
            self._cv.notify_all()

    def fail(self, message: str) -> None:
        with self._cv:
            self._error = message
            self._cv.notify_all()

    def get(self, timeout_s: float) -> Frame | None | str:
        """The newest frame (waiting up to timeout_s for the first), or the grabber's error text."""
        with self._cv:
            if self._frame is None and self._error is None:
                self._cv.wait_for(lambda: self._frame is not None or self._error is not None, timeout_s)
            if self._error is not None and self._frame is None:
                return self._error
            self._taken = True
            return self._frame

    def wait_newer(self, after_index: int | None, not_before: float, until: float) -> Frame | None | str:
        """The newest frame whose index is not `after_index`, taken at perf_counter time
        `not_before` at the earliest; None when none came by `until`; the grabber's error text."""
        with self._cv:
            while True:
                if self._error is not None:
                    return self._error
                now = time.perf_counter()
                f = self._frame
                if now >= not_before and f is not None and f.index != after_index:
                    self._taken = True
                    return f
                if now >= until:
                    return None
                self._cv.wait((until if now >= not_before else min(until, not_before)) - now)

    def error(self) -> str | None:
        return self._error


class OpenCvCamera:
    """A real camera through cv2.VideoCapture: a device index, a video file or a stream URL.

    Live sources (a device or a URL; a file with live=True) are read by a grabber thread into a
    one-frame buffer: `read()` returns the newest frame at once (the same one again, same index,
    when the loop is faster than the camera), stamped with time.perf_counter() when the driver
    delivered it. A frame older than timeout_s means the camera stopped: read() raises. A device
    is also asked for a one-frame driver queue and, with `exposure` set, manual exposure at that
    value (what it accepted is in `settings`). A file with live=True is paced at its own frame
    rate, as a camera would deliver it (a stand-in for a camera in tests and replays).

    A file read without live plays once frame by frame (or loops with loop=True), stamped with
    the video's clock.

    Live sources can also be waited on: `wait_frame()` sleeps until a frame not read yet is
    delivered (the control loop synced to frame arrival, at `frame_period_s`).
    """

    def __init__(self, source: int | str, size: tuple[int, int] = DEFAULT_SIZE, loop: bool = False,
                 timeout_s: float = 2.0, live: bool | None = None, exposure: float | None = None,
                 fps: float | None = None) -> None:
        if isinstance(source, str) and source.strip().isdigit():
            source = int(source)
        self.source = source
        self.size = (int(size[0]), int(size[1]))
        self.loop = loop
        self.timeout_s = timeout_s
        self._cap: Any = None
        self._index = 0
        self._is_file = isinstance(source, str) and "://" not in source
        self.live = (not self._is_file) if live is None else bool(live)
        self.exposure = exposure
        self.requested_fps = fps
        self.settings: list[str] = []   # what the device accepted of the requests above
        self._fps = 0.0
        self._buffer: _LatestFrame | None = None
        self._grabber: threading.Thread | None = None
        self._stop = threading.Event()

    @property
    def description(self) -> str:
        if isinstance(self.source, int):
            return f"camera device {self.source}"
        return f"video file {self.source}" if self._is_file else f"camera stream {self.source}"

    @property
    def frame_period_s(self) -> float:
        """The source's frame period (1 / its frame rate), 0 when unknown or not live."""
        return 1.0 / self._fps if (self.live and self._fps > 0) else 0.0

    def wait_frame(self, after_index: int | None, not_before: float, until: float) -> Frame | None:
        """Live sources: the newest frame whose index is not `after_index`, taken no earlier than
        perf_counter time `not_before`; None when none came by `until`. Otherwise: read()."""
        if self._buffer is None:
            return self.read()
        got = self._buffer.wait_newer(after_index, not_before, until)
        if isinstance(got, str):
            raise PentabotError(got)
        return got

    @property
    def dropped_frames(self) -> int:
        """Frames the grabber replaced before read() took them (live sources)."""
        return self._buffer.dropped if self._buffer is not None else 0

    def open(self) -> None:
        """Open the source; raises PentabotError when it is missing or cannot be decoded."""
        import cv2

        _quiet_opencv()
        if self._is_file and not Path(str(self.source)).is_file():
            raise UsageError(f"{self.description} not found; give a device index, an existing file or a URL")
        if isinstance(self.source, int):
            cap = cv2.VideoCapture(self.source)
            if cap.isOpened():
                self._configure_device(cap)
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
        if self.live:
            self._buffer = _LatestFrame()
            self._stop.clear()
            self._grabber = threading.Thread(target=self._grab_loop, name=f"grabber {self.description}", daemon=True)
            self._grabber.start()

    def _configure_device(self, cap: Any) -> None:
        """Frame size, a one-frame driver queue, the frame rate and fixed exposure, as far as the
        device takes them; each outcome is noted in `settings`."""
        import cv2

        cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.size[0])
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.size[1])
        asks = [("buffer size", cv2.CAP_PROP_BUFFERSIZE, 1.0)]
        if self.requested_fps:
            asks.append(("fps", cv2.CAP_PROP_FPS, float(self.requested_fps)))
        if self.exposure is not None:
            # V4L2 through OpenCV: auto-exposure 1 = manual, 3 = aperture priority (auto)
            asks += [("manual exposure", cv2.CAP_PROP_AUTO_EXPOSURE, 1.0),
                     ("exposure", cv2.CAP_PROP_EXPOSURE, float(self.exposure))]
        for what, prop, value in asks:
            accepted = bool(cap.set(prop, value))
            now = cap.get(prop)
            outcome = f"set ({now:g})" if accepted else f"not supported (is {now:g})"
            self.settings.append(f"{what} {value:g}: {outcome}")

    def _grab_loop(self) -> None:
        import cv2

        assert self._buffer is not None
        period = 1.0 / self._fps if (self._is_file and self._fps > 0) else 0.0
        t_next = time.perf_counter()
        index = 0
        while not self._stop.is_set():
            if period:   # a file stands in for a camera: deliver at its frame rate
                t_next += period
                delay = t_next - time.perf_counter()
                if delay > 0:
                    self._stop.wait(delay)
            ok = self._cap.grab()
            t = time.perf_counter()
            if not ok and self._is_file and self.loop and index > 0:
                self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
                ok = self._cap.grab()
                t = time.perf_counter()
            ok, img = self._cap.retrieve() if ok else (False, None)
            if not ok or img is None:
                end = " (end of the file)" if self._is_file and index > 0 else ""
                self._buffer.fail(f"{self.description} gave no frame{end}; check that it is connected and not in use")
                return
            try:
                img = check_frame_size(img, self.size, self.description)
            except PentabotError as exc:
                self._buffer.fail(str(exc))
                return
            self._buffer.put(Frame(img, t, index))
            index += 1

    def read(self) -> Frame:
        """The next frame (live: the newest); raises PentabotError when the source gives none or
        the wrong size."""
        if self._cap is None:
            raise PentabotError(f"{self.description} is not open; call open() first")
        if self._buffer is not None:
            return self._read_live()
        return self._read_next()

    def _read_live(self) -> Frame:
        assert self._buffer is not None
        got = self._buffer.get(self.timeout_s)
        if isinstance(got, str):
            raise PentabotError(got)
        if got is None:
            raise PentabotError(f"{self.description} gave no frame within {self.timeout_s:g} s; "
                                "check that it is connected and not in use")
        age_s = time.perf_counter() - got.t_capture_s
        if age_s > self.timeout_s:
            why = self._buffer.error() or "no new frame"
            raise PentabotError(f"{self.description}: {why} for {age_s:.1f} s; the camera stopped")
        return got

    def _read_next(self) -> Frame:
        import cv2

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
        self._stop.set()
        if self._grabber is not None:
            self._grabber.join(timeout=2.0)
            self._grabber = None
        self._buffer = None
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
