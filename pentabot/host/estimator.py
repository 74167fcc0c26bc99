"""State estimation on the host: detections -> metric position (calibration), velocity (the
simulator's own VelocityEstimator), time stamps, lost-frame count; and the vision pipeline
(camera -> detector -> estimator) that the control loop measures through."""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from typing import Any
from collections.abc import Sequence

import numpy as np

from pentabot.host.calibration import Calibration
from pentabot.host.detector import Detection, FrameDetector
from pentabot.model.estimator import VelocityEstimator, make_tracker

_YIELD = hasattr(os, "sched_yield")


@dataclass
class Estimate:
    """The ball's state from one frame. When valid is False, pos/vel hold the last good values."""

    pos_m: np.ndarray      # (D,)
    vel_m_s: np.ndarray    # (D,)
    t_s: float             # capture time of the frame
    valid: bool
    lost_frames: int       # consecutive frames without a usable detection


class StateEstimator:
    """Turns per-view detections into position and velocity for one ball.

    Position and velocity come from the tracker the closed-loop bench uses
    (pentabot.model.estimator.BallTracker: gated alpha-beta filter, false detections rejected),
    or, with the scenario's camera.tracker = false, the raw position and the finite-difference
    velocity of the simulator's estimator (with the scenario's smoothing). `update` takes the
    acceleration the controller commanded over the frame interval when it has one
    (`frame_accel_m_s2`), as the bench does. Given the `controller`, a policy gets the estimator
    it was trained with (its `trained_estimator`, `make_tracker`), as in the bench.
    """

    def __init__(self, scenario: Any, calibration: Calibration, controller: Any = None) -> None:
        calibration.check_matches(scenario)
        self.scenario = scenario
        self.calibration = calibration
        self.dim = int(scenario.dim)
        smoothing = float(getattr(getattr(scenario, "camera", None), "velocity_smoothing", 0.0))
        self._vel = VelocityEstimator(1, self.dim, smoothing=smoothing)
        self._tracker = make_tracker(scenario, 1, controller)
        self.reset()

    def reset(self) -> None:
        """Forget the track (the next detection starts it with zero velocity)."""
        self._started = False
        self.lost_frames = 0
        self._last = Estimate(np.asarray(self.scenario.workspace_center_m, dtype=float).copy(),
                              np.zeros(self.dim), 0.0, False, 0)

    def update(self, detections: Sequence[Detection], t_s: float, accel_m_s2: np.ndarray | None = None) -> Estimate:
        """One frame's detections (one per view) taken at t_s -> the estimate; `accel_m_s2` (D,):
        the acceleration the controller knows acted over the frame interval (tracker input)."""
        pixels = [(d.u_px, d.v_px) if d.found else None for d in detections]
        pos = self.calibration.pixel_to_world(pixels)   # None when the views found are not enough
        if pos is None:
            return self._lost_frame(t_s)
        z = pos.tolist()
        if not all(map(math.isfinite, z)):
            return self._lost_frame(t_s)
        if not self._started:
            self._vel.reset(None, pos[None, :], float(t_s), 0.0)
            if self._tracker is not None:
                self._tracker.reset(None, pos[None, :], float(t_s), 0.0)
            vel = np.zeros(self.dim)
            self._started = True
        elif self._tracker is not None:
            pos, vel = self._tracker.update_one(z, float(t_s), accel_m_s2)
        else:
            vel = self._vel.update_one(pos, float(t_s))
        self.lost_frames = 0
        self._last = Estimate(pos, vel, float(t_s), True, 0)
        return self._last

    def _lost_frame(self, t_s: float) -> Estimate:
        """A frame without a usable position: the last good values, marked invalid."""
        self.lost_frames += 1
        last = self._last
        return Estimate(last.pos_m.copy(), last.vel_m_s.copy(), float(t_s), False, self.lost_frames)

    def observation(self, builder: Any, estimate: Estimate, prev_action: np.ndarray, target_m: np.ndarray,
                    t_s: float | None = None) -> np.ndarray:
        """The policy observation (obs_dim,) from pentabot.model.observation.ObservationBuilder
        (`builder`, reset for one env): the same builder as in training."""
        t = estimate.t_s if t_s is None else t_s
        return builder.push_one(estimate.pos_m, estimate.vel_m_s, t, np.asarray(prev_action, dtype=float),
                                np.asarray(target_m, dtype=float))


class VisionPipeline:
    """Camera -> detector -> estimator, as the control loop measures (its `Vision` protocol)."""

    def __init__(self, camera: Any, calibration: Calibration, scenario: Any, window_px: int = 0,
                 controller: Any = None) -> None:
        calibration.check_matches(scenario, tuple(camera.size))
        self.camera = camera
        self.detector = FrameDetector.from_calibration(calibration, window_px=window_px)
        self.estimator = StateEstimator(scenario, calibration, controller)
        self._last_index: int | None = None
        self._last: Any = None
        # () -> (D,) | None: the acceleration the controller knows acted over the latest frame
        # interval (its frame_accel_m_s2; the control loop connects it), the tracker's input
        self.accel_source: Any = None

    def set_controller(self, controller: Any) -> None:
        """Feed `controller` through the estimator it was trained with (a policy's recorded one,
        `make_tracker`); a new track. For pipelines built before the controller was chosen (daemon)."""
        self.estimator = StateEstimator(self.estimator.scenario, self.estimator.calibration, controller)

    @property
    def frame_period_s(self) -> float:
        """The camera's frame period when it can be waited on (frame-synced loop), else 0."""
        if not callable(getattr(self.camera, "wait_frame", None)):
            return 0.0
        return float(getattr(self.camera, "frame_period_s", 0.0) or 0.0)

    def measure(self) -> Any:
        """Read a frame, detect, estimate; a control_loop.Measurement with perf_counter stamps.

        A frame seen before (a camera slower than the loop) is not processed again: the last
        measurement is returned with its frame time, new perf_counter stamps.
        """
        frame = self.camera.read()
        return self._process(frame, time.perf_counter())

    def measure_next(self, not_before: float, until: float, spin_s: float = 0.0) -> Any:
        """Wait for a frame not measured yet (taken no earlier than `not_before`, perf_counter),
        then measure it; when none comes by `until`, the last measurement again (`new_frame`
        False), so the loop still commands the board on time. Cameras with `wait_frame` only.

        `spin_s` > 0: sleep only until `spin_s` before the next frame is due (the last one's
        arrival plus whole frame periods), then poll the camera until it comes (see `_spin_wait`)."""
        if spin_s > 0:
            frame = self._spin_wait(not_before, until, spin_s)
        else:
            frame = self.camera.wait_frame(self._last_index, not_before, until)
        t_capture = time.perf_counter()
        if frame is None:
            if self._last is None:
                return self.measure()
            m = self._last
            return self._repeat(m, t_capture)
        return self._process(frame, t_capture)

    def next_frame_due(self, not_before: float) -> float:
        """When the first frame at or after `not_before` should arrive (perf_counter): the last
        measured frame's arrival plus whole frame periods; `not_before` when either is unknown."""
        fp = self.frame_period_s
        last = self._last
        if fp <= 0 or last is None or not last.t_capture < not_before:
            return not_before
        return last.t_capture + math.ceil((not_before - last.t_capture) / fp - 1e-9) * fp

    def _spin_wait(self, not_before: float, until: float, spin_s: float) -> Any:
        """wait_frame, but sleeping only until `spin_s` before the frame is due; from there on
        the camera is polled (wait_frame with `until` = now returns at once), so the CPU does not
        go idle (a waking CPU, and on a virtual machine a descheduled vCPU, costs tens of µs and
        leaves the caches cold). Each poll yields the CPU: a camera's grabber thread or the
        link's reader at the same SCHED_FIFO priority on this CPU still runs."""
        cam, after = self.camera, self._last_index
        clock = time.perf_counter
        wake = min(self.next_frame_due(not_before) - spin_s, until)
        frame = cam.wait_frame(after, not_before, wake) if clock() < wake else None
        while frame is None:
            now = clock()
            if now >= until:
                return None
            frame = cam.wait_frame(after, not_before, now)
            if frame is None and _YIELD:
                os.sched_yield()
        return frame

    @staticmethod
    def _repeat(m: Any, t_capture: float) -> Any:
        from pentabot.host.control_loop import Measurement

        return Measurement(m.pos_m, m.vel_m_s, m.valid, m.t_s, t_capture, t_capture, t_capture, new_frame=False)

    def _process(self, frame: Any, t_capture: float) -> Any:
        from pentabot.host.control_loop import Measurement

        if self._last is not None and frame.index == self._last_index:
            return self._repeat(self._last, t_capture)
        dets = self.detector.detect(frame.image)
        t_detect = time.perf_counter()
        accel = self.accel_source() if self.accel_source is not None else None
        est = self.estimator.update(dets, frame.t_capture_s, accel)
        t_estimate = time.perf_counter()
        self._last_index = frame.index
        self._last = Measurement(est.pos_m, est.vel_m_s, est.valid, est.t_s, t_capture, t_detect, t_estimate)
        return self._last

    def reset(self) -> None:
        self.detector.reset()
        self.estimator.reset()
        self._last_index, self._last = None, None
