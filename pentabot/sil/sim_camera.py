"""The simulated rig's camera: renders the simulator's ball (pentabot.sil.render_camera) into
frames the host's vision reads exactly as a real camera's; `open_camera` picks it for 'sim'."""

from __future__ import annotations

import collections
from typing import Any
from collections.abc import Callable

import numpy as np

from pentabot.errors import PentabotError
from pentabot.host.camera import DEFAULT_SIZE, CameraSource, Frame, OpenCvCamera
from pentabot.host.shm_camera import SCHEME as SHM_SCHEME
from pentabot.host.shm_camera import SharedFrameCamera
from pentabot.sil.render_camera import RenderSettings, Renderer, rig_geometry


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
    def for_scenario(cls, scenario: Any, seed: int = 0, **kw: Any) -> SimCamera:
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

    def __enter__(self) -> SimCamera:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()



def open_camera(spec: str, scenario: Any = None, size: tuple[int, int] = DEFAULT_SIZE, seed: int = 0,
                **sim_kw: Any) -> CameraSource:
    """A camera from a command-line spec: 'sim', a device index ('0'), a video file, a URL, or
    'shm:PATH' (frames another process publishes in shared memory, e.g. `pentabot hil`)."""
    if spec.startswith(SHM_SCHEME):
        return SharedFrameCamera(spec[len(SHM_SCHEME):], size=size)
    if spec == "sim":
        if scenario is None:
            raise PentabotError("--camera sim needs a scenario (--scenario 2d|3d)")
        return SimCamera(scenario, seed=seed, size=size, **sim_kw)
    return OpenCvCamera(spec, size=size)
