"""The host control loop: camera -> vision -> estimate -> observation -> controller -> board.

One loop serves a real rig (paced by the wall clock) and the closed loop in software
(`world` given: the simulated ball is advanced by one control period with the duties the
firmware actually applied, in lock step, so it runs as fast as the machine allows and at
any control period, 1 ms included).

Every exit path ends with the coils off and a final event row in the telemetry log.
"""

from __future__ import annotations

import signal
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Protocol
from collections.abc import Callable

import numpy as np

from pentabot.host.safety import MESSAGES, StopReason, coils_off
from pentabot.host.telemetry_log import TelemetryLog
from pentabot.model.controller import ControlInput, Controller, initial_previous_action, previous_action
from pentabot.model.observation import ObservationBuilder


class World(Protocol):
    """The simulated rig in the software-closed loop (absent on a real rig)."""

    def advance(self, period_s: float) -> None:
        """Step the simulated ball by one control period with the firmware's applied duties."""

    @property
    def true_pos_m(self) -> np.ndarray: ...


class Vision(Protocol):
    """Frame source plus detector plus estimator, as the loop sees them."""

    def measure(self) -> Measurement: ...


@dataclass
class Measurement:
    """One cycle's estimate with its time stamps (perf_counter seconds)."""

    pos_m: np.ndarray
    vel_m_s: np.ndarray
    valid: bool
    t_s: float                 # time of the frame on the loop's clock (sim time or wall time)
    t_capture: float           # perf_counter when the frame was available
    t_detect: float            # after detection
    t_estimate: float          # after estimation


@dataclass
class LoopConfig:
    """Settings of one run of the control loop."""

    period_s: float = 0.010           # control period (the paper's 10 ms)
    duration_s: float = 10.0          # stop after this much loop time
    lost_frames_limit: int = 10       # consecutive camera frames without a ball -> safe stop
    realtime: bool = True             # pace to the wall clock (rig); False: lock step with `world`
    reconnect_timeout_s: float = 2.0  # how long a lost serial link may take to come back
    workspace_margin_m: float = 0.002  # tolerance outside the box before OUT_OF_WORKSPACE
    lockstep: bool = False            # wait for the board's answer to each command (closed sim loop)
    lockstep_timeout_s: float = 0.5


@dataclass
class LoopResult:
    """What a run produced: the stop reason and the per-cycle traces the metrics need."""

    reason: StopReason
    message: str
    cycles: int
    t_s: np.ndarray
    pos_m: np.ndarray          # estimated
    true_pos_m: np.ndarray     # simulator truth (NaN on a rig)
    target_m: np.ndarray
    duty: np.ndarray
    timings_s: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.reason.is_fault


TIMING_KEYS = ("detect", "estimate", "infer", "send", "total")


def log_columns(dim: int, n_coils: int, obs_dim: int, telemetry_fields: list[str]) -> list[str]:
    """Column names of the telemetry log, units in the names."""
    ax = "xyz"[:dim] if dim == 3 else "xy"
    cols = ["cycle", "t_s", "t_capture", "t_detect", "t_estimate", "t_infer", "t_send"]
    cols += [f"pos_{a}_m" for a in ax] + [f"vel_{a}_m_s" for a in ax] + [f"target_{a}_m" for a in ax]
    cols += [f"true_pos_{a}_m" for a in ax] + ["valid"]
    cols += [f"obs_{i}" for i in range(obs_dim)]
    cols += [f"action_{i}" for i in range(n_coils)] + [f"duty_{i}" for i in range(5)]
    cols += [f"fw_{f}" for f in telemetry_fields]
    cols += ["detail"]
    return cols


class ControlLoop:
    """Runs one control session; see the module docstring."""

    def __init__(self, scenario: Any, vision: Vision, controller: Controller, link: Any,
                 target_at: Callable[[float], np.ndarray], config: LoopConfig,
                 log: TelemetryLog | None = None, world: World | None = None,
                 telemetry_fields: list[str] | None = None,
                 on_cycle: Callable[[int, float], None] | None = None) -> None:
        self.scenario = scenario
        self.on_cycle = on_cycle  # called at the start of every cycle with (k, t_s): fault injection
        self.vision = vision
        self.controller = controller
        self.link = link
        self.target_at = target_at
        self.config = config
        self.log = log
        self.world = world
        self.telemetry_fields = telemetry_fields or []
        self.builder = ObservationBuilder(scenario)
        self._stop_signal = threading.Event()
        self.n_coils = len(scenario.coil_centers_m)
        self.dim = int(scenario.dim)
        lo = np.asarray(scenario.workspace_center_m) - np.asarray(scenario.workspace_size_m) / 2
        hi = np.asarray(scenario.workspace_center_m) + np.asarray(scenario.workspace_size_m) / 2
        self._lo = lo - config.workspace_margin_m
        self._hi = hi + config.workspace_margin_m

    # -- signals ---------------------------------------------------------------------------
    def request_stop(self, *_: object) -> None:
        """Ask the loop to stop at the end of this cycle (signal handlers call this)."""
        self._stop_signal.set()

    def _install_signals(self) -> list[tuple[int, Any]]:
        if threading.current_thread() is not threading.main_thread():
            return []
        old = []
        for sig in (signal.SIGINT, signal.SIGTERM):
            old.append((sig, signal.signal(sig, self.request_stop)))
        return old

    # -- the loop -------------------------------------------------------------------------
    def run(self) -> LoopResult:
        """Run until done or a fault; the coils are off when this returns (or raises)."""
        cfg = self.config
        n_max = max(1, int(round(cfg.duration_s / cfg.period_s)))
        D, C = self.dim, self.n_coils
        t_tr = np.full(n_max, np.nan)
        pos_tr = np.full((n_max, D), np.nan)
        true_tr = np.full((n_max, D), np.nan)
        tgt_tr = np.full((n_max, D), np.nan)
        duty_tr = np.zeros((n_max, C))
        timings = {k: np.full(n_max, np.nan) for k in TIMING_KEYS}
        self.builder.reset(1)
        self.controller.reset()
        prev_action: np.ndarray | None = None  # set from the first measurement (hold duty there)
        lost, last_frame_t = 0, float("nan")
        reason, detail = StopReason.DONE, {}
        old_handlers = self._install_signals()
        if self.log:
            self.log.event("start", detail=f"period_s={cfg.period_s} controller={self.controller.name}")
        k = 0
        t_next = time.perf_counter()
        try:
            for k in range(n_max):
                if self.on_cycle is not None:
                    self.on_cycle(k, k * cfg.period_s)
                if self._stop_signal.is_set():
                    reason = StopReason.SIGNAL
                    break
                try:
                    m = self.vision.measure()
                except Exception as exc:  # a camera that stops giving frames
                    reason, detail = StopReason.CAMERA_ERROR, {"detail": str(exc)}
                    break
                t_s = k * cfg.period_s if not cfg.realtime else m.t_s
                target = np.asarray(self.target_at(t_s), dtype=float)
                if not m.valid:
                    # count camera frames, not cycles: a loop faster than the camera sees a frame twice
                    if m.t_s != last_frame_t:
                        lost += 1
                        last_frame_t = m.t_s
                    if lost >= cfg.lost_frames_limit:
                        reason, detail = StopReason.BALL_LOST, {"n": lost}
                        break
                else:
                    lost = 0
                    if np.any(m.pos_m < self._lo) or np.any(m.pos_m > self._hi):
                        reason = StopReason.OUT_OF_WORKSPACE
                        detail = {"pos_mm": np.round(m.pos_m * 1e3, 1).tolist()}
                        break
                if prev_action is None:
                    prev_action = self._initial_previous_action(m.pos_m if m.valid else None)
                # the frame's own time stamp, as the envs and the bench use it (frame ages)
                obs = self.builder.push(m.pos_m[None], m.vel_m_s[None], np.array([m.t_s]),
                                        prev_action[None], target[None])[0]
                inp = ControlInput(pos_m=m.pos_m, vel_m_s=m.vel_m_s, target_m=target, t_s=t_s, obs=obs)
                action = np.asarray(self.controller.act(inp), dtype=float).reshape(-1)
                t_infer = time.perf_counter()
                if action.shape != (C,) or not np.all(np.isfinite(action)):
                    reason, detail = StopReason.POLICY_NAN, {"action": action.tolist()}
                    break
                duty = np.clip(action, -1.0, 1.0)
                duties5 = np.zeros(5)
                duties5[:C] = duty
                try:
                    telem = self._send(duties5)
                except Exception as exc:
                    flags = int(getattr(self.link, "faults", 0) or 0)
                    if flags:
                        reason, detail = StopReason.FIRMWARE_FAULT, {"detail": ", ".join(self._decode(flags))}
                        break
                    if not self._recover_link(exc):
                        reason, detail = StopReason.SERIAL_ERROR, {"detail": str(exc)}
                        break
                    telem = None
                t_send = time.perf_counter()
                faults = self._fault_names(telem)
                if faults:
                    reason, detail = StopReason.FIRMWARE_FAULT, {"detail": ", ".join(faults)}
                    break
                prev_action = previous_action(self.controller, action)
                t_tr[k], pos_tr[k], tgt_tr[k], duty_tr[k] = t_s, m.pos_m, target, duty
                if self.world is not None:
                    true_tr[k] = self.world.true_pos_m
                for key, val in (("detect", m.t_detect - m.t_capture), ("estimate", m.t_estimate - m.t_detect),
                                 ("infer", t_infer - m.t_estimate), ("send", t_send - t_infer),
                                 ("total", t_send - m.t_capture)):
                    timings[key][k] = val
                if self.log:
                    self._log_cycle(k, t_s, m, target, obs, action, duties5, telem, true_tr[k], t_infer, t_send)
                if self.world is not None:
                    self.world.advance(cfg.period_s)
                if cfg.realtime:
                    t_next += cfg.period_s
                    delay = t_next - time.perf_counter()
                    if delay > 0:
                        time.sleep(delay)
                    else:
                        t_next = time.perf_counter()
            else:
                k = n_max
        finally:
            coils_off(self.link, latch=reason.is_fault)
            for sig, handler in old_handlers:
                signal.signal(sig, handler)
        message = MESSAGES[reason].format(**{"n": lost, "pos_mm": "?", "action": "?", "detail": "", **detail})
        if self.log:
            self.log.event("stop", detail=f"{reason.value}: {message}")
        n = k if reason is not StopReason.DONE else n_max
        return LoopResult(reason=reason, message=message, cycles=n, t_s=t_tr[:n], pos_m=pos_tr[:n],
                          true_pos_m=true_tr[:n], target_m=tgt_tr[:n], duty=duty_tr[:n],
                          timings_s={key: v[:n] for key, v in timings.items()})

    # -- helpers --------------------------------------------------------------------------
    def _initial_previous_action(self, pos_m: np.ndarray | None) -> np.ndarray:
        """As the envs start an episode: the duty that holds the ball where it is first seen."""
        from pentabot.model.field import hold_currents

        if pos_m is None:
            return np.zeros(self.n_coils)
        hold, _ = hold_currents(np.asarray(pos_m, float)[None, :], self.scenario)
        return initial_previous_action(self.controller, self.scenario, pos_m, hold[0])

    def _recover_link(self, exc: Exception) -> bool:
        """Try to reconnect within the configured time; coils are off meanwhile (firmware watchdog)."""
        if self.log:
            self.log.event("link_lost", detail=str(exc))
        reconnect = getattr(self.link, "reconnect", None)
        if reconnect is None:
            return False
        try:
            reconnect(timeout_s=self.config.reconnect_timeout_s)
        except Exception as exc2:
            if self.log:
                self.log.event("reconnect_failed", detail=str(exc2))
            return False
        if self.log:
            self.log.event("reconnected")
        return True

    def _send(self, duties5: np.ndarray) -> Any:
        """Send the duties; in lock step wait for the board's telemetry answering them, so the
        simulated world steps with what the firmware applied. Returns the latest telemetry."""
        if self.config.lockstep:
            return self.link.set_duties_and_wait(duties5, timeout_s=self.config.lockstep_timeout_s)
        self.link.set_duties(duties5)
        getter = getattr(self.link, "latest_telemetry", None)
        return getter() if getter else None

    @staticmethod
    def _decode(flags: int) -> list[str]:
        from pentabot.host.link import fault_names

        return fault_names(flags) or [f"0x{flags:04x}"]

    @staticmethod
    def _fault_names(telem: Any) -> list[str]:
        if telem is None:
            return []
        names = getattr(telem, "fault_names", None)
        if callable(names):
            return list(names())
        flags = int(getattr(telem, "faults", 0) or 0)
        return ControlLoop._decode(flags) if flags else []

    def _log_cycle(self, k: int, t_s: float, m: Measurement, target: np.ndarray, obs: np.ndarray,
                   action: np.ndarray, duties5: np.ndarray, telem: Any, true_pos: np.ndarray,
                   t_infer: float, t_send: float) -> None:
        ax = "xyz" if self.dim == 3 else "xy"
        row: dict[str, Any] = {"cycle": k, "t_s": t_s, "t_capture": m.t_capture, "t_detect": m.t_detect,
                               "t_estimate": m.t_estimate, "t_infer": t_infer, "t_send": t_send,
                               "valid": int(m.valid)}
        for i, a in enumerate(ax):
            row[f"pos_{a}_m"] = float(m.pos_m[i])
            row[f"vel_{a}_m_s"] = float(m.vel_m_s[i])
            row[f"target_{a}_m"] = float(target[i])
            row[f"true_pos_{a}_m"] = float(true_pos[i])
        for i, v in enumerate(obs):
            row[f"obs_{i}"] = float(v)
        for i, v in enumerate(action):
            row[f"action_{i}"] = float(v)
        for i, v in enumerate(duties5):
            row[f"duty_{i}"] = float(v)
        if telem is not None:
            src = getattr(telem, "msg", telem)  # a link TelemetrySample wraps the decoded message
            for f in self.telemetry_fields:
                v = getattr(src, f, "")
                row[f"fw_{f}"] = v if not isinstance(v, (list, tuple)) else " ".join(map(str, v))
        self.log.row(row)

