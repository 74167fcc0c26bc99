"""The host control loop: camera -> vision -> estimate -> observation -> controller -> board.

One loop serves a real rig (paced by the wall clock) and the closed loop in software
(`world` given: the simulated ball is advanced by one control period with the duties the
firmware actually applied, in lock step, so it runs as fast as the machine allows and at
any control period, 1 ms included).

On the wall clock the cycle starts when a frame arrives, not on a free-running timer, where
the camera can be waited on (a live OpenCV camera, the shared-memory camera of `pentabot hil`)
and delivers a frame at least once per control period: after cycle k, whose frame arrived at
A_k, the loop sleeps until a frame newer than the last one is there, taken no earlier than
A_k + T - F/2 (T the control period, F the frame period: a faster camera's frames in between
are skipped) and waited for until A_k + 1.5 T. A frame that has not come by then is late: the
cycle runs on the last measurement (the board is still commanded, its watchdog fed) and the
next one re-anchors. With `spin_s` (`--spin-us`) the loop sleeps only until that long before the
frame is due and then polls the camera for it, so the CPU stays awake and its caches warm
between frames, at the cost of that much CPU time per cycle. Every cycle's deadline is its
start + T: a command written later is an overrun. Both are counted (LoopResult.overruns,
.late_frames), logged as `deadline` events (the first MAX_DEADLINE_EVENTS) and summed up in a
`timing` event at the end. Under SCHED_FIFO with the kernel's real-time cap
(`cpu_budget_share`, set by `run --realtime`) the process keeps within a CPU budget
(host.realtime.CpuBudget): after a cycle that leaves it over, the loop sleeps the debt (at
most 20 ms) and skips the spin, so the kernel never has to stop it for ~50 ms. Other cameras
(a video file, a camera that cannot be waited on, one slower than the loop) run on the timer
(`t_next += T`, sleep until then).

Every exit path ends with the coils off and a final event row in the telemetry log.
"""

from __future__ import annotations

import math
import os
import signal
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Protocol
from collections.abc import Callable

import numpy as np

from pentabot.errors import PentabotError, UsageError
from pentabot.host.realtime import CpuBudget
from pentabot.host.safety import MESSAGES, StopReason, coils_off
from pentabot.host.telemetry_log import RowLog, telemetry_values
from pentabot.model.controller import (
    ControlInput,
    Controller,
    handover_current_a,
    initial_previous_action,
    previous_action,
)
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
    new_frame: bool = True     # False: no new frame came in time, the last measurement again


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
    frame_sync: bool = True           # on the wall clock: start each cycle at a frame's arrival (module docstring)
    spin_s: float = 0.0               # frame-synced: sleep until this long before a frame is due, then poll for it
    # Under SCHED_FIFO with the kernel's real-time cap: the share of a CPU the process keeps under
    # (host.realtime.CpuBudget; None: no budget). Past the cap the kernel stops the loop, its link
    # reader and its log writer for ~50 ms a second; within it a loop that cannot keep up sleeps a
    # little after a cycle and misses some deadlines instead.
    cpu_budget_share: float | None = None
    # On the wall clock: stop (link_stall) once the board has confirmed none of the frames sent in
    # this long (the link's unconfirmed_s): its watchdog (100 ms) no longer sees this host's timing,
    # and a board that far behind makes every later check (applied duties, faults) stale.
    link_stall_s: float = 0.25
    # The duties (C,) driving the coils when the loop takes over (the ball held by whatever held it
    # before: a previous stage, an excitation run's holder, the simulated rig's start). The
    # controller is handed the currents they drive (its `handover`, bumpless transfer: a
    # baseline's load gain starts at what they say about the rig). None: nothing is known, the
    # controller starts from its own model (cold).
    handover_duty: tuple[float, ...] | None = None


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
    signal: int | None = None  # the signal number that stopped it (reason SIGNAL)
    frame_synced: bool = False  # cycles started at frame arrival (else on the timer or in lock step)
    overruns: int = 0           # cycles whose command was written later than start + period
    late_frames: int = 0        # frame-synced cycles that ran on the last measurement (no frame in time)
    budget_sleeps: int = 0      # sleeps after a cycle that kept the process within its CPU budget
    budget_sleep_s: float = 0.0  # their total length

    @property
    def ok(self) -> bool:
        return not self.reason.is_fault


TIMING_KEYS = ("detect", "estimate", "observe", "infer", "send", "total")
# The software-closed loop runs in lock step, slower than real time on a busy machine, while
# the firmware's watchdog counts wall time: it gets this watchdog instead of a rig's 100 ms.
LOCKSTEP_WATCHDOG_MS = 500
# The traces are preallocated: a run may last at most this many cycles (5.6 h at 10 ms).
MAX_CYCLES = 2_000_000
MAX_DEADLINE_EVENTS = 1000   # deadline events logged per run (the counts go on)
SYNC_TOLERANCE = 1.05        # a camera frame period up to this x the control period is synced to
MAX_BUDGET_SLEEP_S = 0.02    # the longest sleep for the CPU budget at once (the board's watchdog is 100 ms)
START_DEBT_MAX_S = 2.0       # the longest the loop sleeps off its start-up debt before its first command


def log_columns(dim: int, n_coils: int, obs_dim: int, telemetry_fields: list[str],
                extra: tuple[str, ...] | list[str] = ()) -> list[str]:
    """Column names of the telemetry log, units in the names; `extra`: the controller's own
    per-cycle values (its `log_values()`, e.g. the excitation of an identification run)."""
    ax = "xyz"[:dim] if dim == 3 else "xy"
    cols = ["cycle", "t_s", "t_capture", "t_detect", "t_estimate", "t_observe", "t_infer", "t_send"]
    cols += [f"pos_{a}_m" for a in ax] + [f"vel_{a}_m_s" for a in ax] + [f"target_{a}_m" for a in ax]
    cols += [f"true_pos_{a}_m" for a in ax] + ["valid"]
    cols += [f"obs_{i}" for i in range(obs_dim)]
    cols += [f"action_{i}" for i in range(n_coils)] + [f"duty_{i}" for i in range(5)]
    cols += [f"fw_{f}" for f in telemetry_fields]
    cols += list(extra)
    cols += ["detail"]
    return cols


@dataclass
class Stop:
    """Why a run stops, with the values its message (safety.MESSAGES) names."""

    reason: StopReason
    detail: dict[str, Any] = field(default_factory=dict)


@dataclass
class Cycle:
    """What one control cycle has produced so far; the stop checks read it."""

    k: int
    t_s: float
    m: Measurement
    target: np.ndarray
    obs: np.ndarray | None = None
    action: np.ndarray | None = None      # the controller's raw output
    duties5: np.ndarray = field(default_factory=lambda: np.zeros(5))  # what was sent, clipped
    telem: Any = None                     # the board's telemetry after the send (None: none)
    send_error: Exception | None = None   # the send raised this
    t_observe: float = float("nan")       # perf_counter after the observation was built
    t_infer: float = float("nan")         # perf_counter after the controller
    t_send: float = float("nan")          # perf_counter after the send


StopCheck = Callable[[Cycle], "Stop | None"]


class _Trace:
    """Per-cycle arrays of one run, preallocated for the longest run."""

    def __init__(self, n_max: int, dim: int, n_coils: int) -> None:
        self.t_s = np.full(n_max, np.nan)
        self.pos_m = np.full((n_max, dim), np.nan)
        self.true_pos_m = np.full((n_max, dim), np.nan)
        self.target_m = np.full((n_max, dim), np.nan)
        self.duty = np.zeros((n_max, n_coils))
        self.timings = {key: np.full(n_max, np.nan) for key in TIMING_KEYS}

    def record(self, cyc: Cycle, n_coils: int, true_pos_m: np.ndarray | None) -> None:
        k, m = cyc.k, cyc.m
        self.t_s[k], self.pos_m[k], self.target_m[k] = cyc.t_s, m.pos_m, cyc.target
        self.duty[k] = cyc.duties5[:n_coils]
        if true_pos_m is not None:
            self.true_pos_m[k] = true_pos_m
        # A cycle on the last measurement (no new frame in time) ran no detection or estimation:
        # its stages are not measurements of them, and its total not a whole cycle's (NaN, left
        # out of the figures; the late frames are counted apart)
        skipped = float("nan") if not m.new_frame else None
        for key, val in (("detect", m.t_detect - m.t_capture), ("estimate", m.t_estimate - m.t_detect),
                         ("observe", cyc.t_observe - m.t_estimate), ("infer", cyc.t_infer - cyc.t_observe),
                         ("send", cyc.t_send - cyc.t_infer),
                         ("total", cyc.t_send - m.t_capture)):
            self.timings[key][k] = skipped if skipped is not None and key in ("detect", "estimate", "total") else val

    def result(self, reason: StopReason, message: str, n: int) -> LoopResult:
        return LoopResult(reason=reason, message=message, cycles=n, t_s=self.t_s[:n], pos_m=self.pos_m[:n],
                          true_pos_m=self.true_pos_m[:n], target_m=self.target_m[:n], duty=self.duty[:n],
                          timings_s={key: v[:n] for key, v in self.timings.items()})


class ControlLoop:
    """Runs one control session; see the module docstring."""

    def __init__(self, scenario: Any, vision: Vision, controller: Controller, link: Any,
                 target_at: Callable[[float], np.ndarray], config: LoopConfig,
                 log: RowLog | None = None, world: World | None = None,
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
        # the tracker takes the acceleration a model-based controller knows it commanded (as the bench does)
        if hasattr(vision, "accel_source") and callable(getattr(controller, "frame_accel_m_s2", None)):
            vision.accel_source = controller.frame_accel_m_s2  # pyright: ignore[reportAttributeAccessIssue]
        self._stop_signal = threading.Event()
        self._signum: int | None = None
        self.n_coils = len(scenario.coil_centers_m)
        self.dim = int(scenario.dim)
        lo = np.asarray(scenario.workspace_center_m) - np.asarray(scenario.workspace_size_m) / 2
        hi = np.asarray(scenario.workspace_center_m) + np.asarray(scenario.workspace_size_m) / 2
        self._lo = lo - config.workspace_margin_m
        self._hi = hi + config.workspace_margin_m
        self._bounds = list(zip(self._lo.tolist(), self._hi.tolist(), strict=True))   # per axis, plain floats
        self._prev_action: np.ndarray | None = None
        self._lost, self._last_frame_t = 0, float("nan")
        self._wait: tuple[float, float] | None = None   # the next cycle's frame wait (not_before, until)
        self._t_start = 0.0                              # perf_counter when this cycle's frame was read
        self._yield = hasattr(os, "sched_yield")
        self.overruns = self.late_frames = 0
        self.budget: CpuBudget | None = None
        self._t_first_send: float | None = None   # time.monotonic() at this run's first send (check_link_stall)
        # The stop checks, in order, by the stage of the cycle after which they run. To add one,
        # write a method `(Cycle) -> Stop | None` and append it to the right list.
        self.measurement_checks: list[StopCheck] = [self.check_ball_lost, self.check_out_of_workspace]
        self.action_checks: list[StopCheck] = [self.check_action_finite]
        self.send_checks: list[StopCheck] = [self.check_link, self.check_firmware_fault, self.check_duty_mismatch,
                                             self.check_link_stall]

    # -- signals ---------------------------------------------------------------------------
    def request_stop(self, signum: int | None = None, *_: object) -> None:
        """Ask the loop to stop at the end of this cycle (signal handlers call this)."""
        if signum is not None and self._signum is None:
            self._signum = int(signum)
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
        if not (np.isfinite(cfg.duration_s) and np.isfinite(cfg.period_s) and cfg.duration_s > 0
                and cfg.period_s > 0):
            raise UsageError(f"a run needs a finite duration and period > 0, got {cfg.duration_s} s and "
                             f"{cfg.period_s} s")
        if not (math.isfinite(cfg.spin_s) and 0.0 <= cfg.spin_s < cfg.period_s):
            raise UsageError(f"--spin-us {cfg.spin_s * 1e6:g} must be >= 0 and shorter than the "
                             f"{cfg.period_s * 1e3:g} ms period (a loop that spins all the time starves the rest)")
        n_max = max(1, int(round(cfg.duration_s / cfg.period_s)))
        if n_max > MAX_CYCLES:
            raise UsageError(f"{cfg.duration_s:g} s at {cfg.period_s * 1e3:g} ms is {n_max} cycles, more than one "
                             f"run records ({MAX_CYCLES}): run shorter sessions")
        trace = _Trace(n_max, self.dim, self.n_coils)
        self.builder.reset(1)
        self.controller.reset()
        self._prev_action = None  # set from the first measurement (hold duty there)
        self._lost, self._last_frame_t = 0, float("nan")
        self._t_first_send = None
        stop: Stop | None = None
        old_handlers = self._install_signals()
        if self.log:
            self.log.event("start", detail=f"period_s={cfg.period_s} controller={self.controller.name}")
        k = 0
        t_next = time.perf_counter()
        frame_period = self._sync_period()
        self._wait, self.overruns, self.late_frames = None, 0, 0
        share = cfg.cpu_budget_share
        self.budget = CpuBudget(share) if cfg.realtime and share is not None else None
        try:
            if self.budget is not None:
                self._start_within_budget()
            for k in range(n_max):
                stop = self._cycle(k, trace)
                if stop is not None:
                    break
                slept = self._keep_budget()
                if frame_period:
                    a = self._t_start
                    # after a budget sleep the next frame is waited for up to half a period from now
                    until = max(a + 1.5 * cfg.period_s, time.perf_counter() + 0.5 * cfg.period_s) if slept \
                        else a + 1.5 * cfg.period_s
                    self._wait = (a + cfg.period_s - frame_period / 2, until)
                elif cfg.realtime:
                    t_next += cfg.period_s
                    delay = t_next - time.perf_counter()
                    if delay > 0:
                        self._sleep_until(t_next, delay)
                    else:
                        t_next = time.perf_counter()
            else:
                k = n_max
        except BaseException as exc:  # a bug or Ctrl-C inside a cycle: the log still says how it ended
            if self.log:
                self.log.event("stop", detail=f"error: {type(exc).__name__}: {exc}")
            raise
        finally:
            reason = stop.reason if stop is not None else StopReason.DONE
            coils_off(self.link, latch=reason.is_fault)
            for sig, handler in old_handlers:
                signal.signal(sig, handler)
        detail = stop.detail if stop is not None else {}
        signame = signal.Signals(self._signum).name if self._signum else "signal"
        message = MESSAGES[reason].format(**{"n": self._lost, "pos_mm": "?", "action": "?", "detail": "",
                                             "signal": signame, **detail})
        n_done = k if reason is not StopReason.DONE else n_max
        if self.log:
            self._log_link_stats()
            if cfg.realtime:
                budget = self.budget
                spent = (f" budget_sleeps={budget.sleeps} budget_sleep_ms={budget.slept_s * 1e3:.1f}"
                         if budget is not None else "")
                self.log.event("timing", detail=(f"frame_synced={int(bool(frame_period))} cycles={n_done} "
                                                 f"overruns={self.overruns} late_frames={self.late_frames}{spent}"))
            self.log.event("stop", detail=f"{reason.value}: {message}")
        result = trace.result(reason, message, n_done)
        result.signal = self._signum if reason is StopReason.SIGNAL else None
        result.frame_synced, result.overruns, result.late_frames = bool(frame_period), self.overruns, self.late_frames
        if self.budget is not None:
            result.budget_sleeps, result.budget_sleep_s = self.budget.sleeps, self.budget.slept_s
        return result

    def _start_within_budget(self) -> None:
        """Before the first command (the board's watchdog not armed yet): the first cycle's extra
        work (the hold currents at the first position, the controller's handover: ~0.2 s, ~0.7 s
        on a loaded machine, all at SCHED_FIFO) done from a first frame, and its CPU debt slept
        off in full, so the kernel's cap cannot stop the loop right after it starts driving."""
        try:
            m = self.vision.measure()
        except Exception:  # noqa: BLE001 (the first cycle reports a camera that gives nothing)
            return
        if m.valid:
            self._prev_action = self._initial_previous_action(m.pos_m)
            self._handover(m.pos_m)
        reset = getattr(self.vision, "reset", None)
        if callable(reset):
            # this frame only placed the hold: the track starts at the loop's first frame (a replayed
            # or restarted camera's clock need not run on from it; a tracker would extrapolate the gap)
            reset()
        budget = self.budget
        assert budget is not None
        deadline = time.perf_counter() + START_DEBT_MAX_S
        while (debt := budget.debt_s()) > 0.0 and time.perf_counter() < deadline:
            t0 = time.perf_counter()
            time.sleep(min(debt, MAX_BUDGET_SLEEP_S))
            budget.note_sleep(time.perf_counter() - t0)

    def _keep_budget(self) -> bool:
        """After a cycle: sleep what the CPU budget asks (config.cpu_budget_share), at most
        MAX_BUDGET_SLEEP_S; whether it slept."""
        budget = self.budget
        if budget is None:
            return False
        debt = budget.debt_s()
        if debt <= 0.0:
            return False
        t0 = time.perf_counter()
        time.sleep(min(debt, MAX_BUDGET_SLEEP_S))
        budget.note_sleep(time.perf_counter() - t0)
        return True

    def _spin_s(self) -> float:
        """This wait's spin: config.spin_s, or 0 when spinning it would leave the CPU budget."""
        spin = self.config.spin_s
        if spin > 0 and self.budget is not None and not self.budget.can_spend(spin):
            return 0.0
        return spin

    def _sleep_until(self, t: float, delay: float) -> None:
        """The timer loop's wait: a sleep, its last `spin_s` spent polling the clock (yielding)."""
        spin = self._spin_s()
        if delay > spin:
            time.sleep(delay - spin)
        if spin > 0:
            clock = time.perf_counter
            while clock() < t:
                if self._yield:
                    os.sched_yield()

    def _sync_period(self) -> float:
        """The camera's frame period when this run's cycles start at frame arrival, else 0."""
        cfg = self.config
        if not (cfg.realtime and cfg.frame_sync and callable(getattr(self.vision, "measure_next", None))):
            return 0.0
        fp = float(getattr(self.vision, "frame_period_s", 0.0) or 0.0)
        return fp if 0.0 < fp <= SYNC_TOLERANCE * cfg.period_s else 0.0

    def _check_deadline(self, cyc: Cycle) -> None:
        """Count (and log, the first MAX_DEADLINE_EVENTS) an overrun or a late frame."""
        work = cyc.t_send - cyc.m.t_capture
        late = self._wait is not None and not cyc.m.new_frame
        over = work > self.config.period_s
        if not (late or over):
            return
        self.overruns += int(over)
        self.late_frames += int(late)
        if self.log and self.overruns + self.late_frames <= MAX_DEADLINE_EVENTS:
            what = "overrun" if over else "late_frame"
            self.log.event("deadline", detail=f"{what} cycle={cyc.k} work_ms={work * 1e3:.3f}")

    def _cycle(self, k: int, trace: _Trace) -> Stop | None:
        """One control cycle: measure, act, send, each stage followed by its stop checks."""
        cfg = self.config
        if self.on_cycle is not None:
            self.on_cycle(k, k * cfg.period_s)
        if self._stop_signal.is_set():
            return Stop(StopReason.SIGNAL)
        try:
            wait = self._wait
            spin = self._spin_s() if wait is not None else 0.0
            if wait is None:
                m = self.vision.measure()
            elif spin > 0:
                m = self.vision.measure_next(*wait, spin_s=spin)  # pyright: ignore[reportAttributeAccessIssue]
            else:
                m = self.vision.measure_next(*wait)  # pyright: ignore[reportAttributeAccessIssue]
        except Exception as exc:  # a camera that stops giving frames
            return Stop(StopReason.CAMERA_ERROR, {"detail": str(exc)})
        self._t_start = m.t_capture
        t_s = k * cfg.period_s if not cfg.realtime else m.t_s
        cyc = Cycle(k=k, t_s=t_s, m=m, target=np.asarray(self.target_at(t_s), dtype=float))
        if (stop := self._first_stop(self.measurement_checks, cyc)) is not None:
            return stop
        if self._prev_action is None:
            self._prev_action = self._initial_previous_action(m.pos_m if m.valid else None)
            self._handover(m.pos_m if m.valid else None)
        # the frame's own time stamp, as the envs and the bench use it (frame ages)
        obs = self.builder.push_one(m.pos_m, m.vel_m_s, m.t_s, self._prev_action, cyc.target)
        cyc.obs = obs
        cyc.t_observe = time.perf_counter()
        inp = ControlInput(pos_m=m.pos_m, vel_m_s=m.vel_m_s, target_m=cyc.target, t_s=t_s, obs=obs)
        try:
            cyc.action = np.asarray(self.controller.act(inp), dtype=float).reshape(-1)
        except PentabotError as exc:  # a policy that refuses its own output (NaN, wrong width)
            return Stop(StopReason.POLICY_NAN, {"action": f"({exc})"})
        cyc.t_infer = time.perf_counter()
        if (stop := self._first_stop(self.action_checks, cyc)) is not None:
            return stop
        # clipped to [-1, 1] in plain floats (the action is finite, checked): one numpy call, not four
        cyc.duties5[: self.n_coils] = [-1.0 if a < -1.0 else 1.0 if a > 1.0 else a for a in cyc.action.tolist()]
        try:
            cyc.telem = self._send(cyc.duties5)
        except Exception as exc:
            cyc.send_error = exc
        cyc.t_send = time.perf_counter()
        if (stop := self._first_stop(self.send_checks, cyc)) is not None:
            return stop
        self._prev_action = previous_action(self.controller, cyc.action)
        if cfg.realtime:
            self._check_deadline(cyc)
            if self._yield:
                # The link's reader thread shares this thread's CPU and SCHED_FIFO priority, so it
                # runs only when the loop blocks; a loop that overruns never waits for its frame and
                # would starve it (answers pile up, round trips grow, the board drops replies).
                # One yield per cycle lets it in (~1 µs when it has nothing to do).
                os.sched_yield()
        true_pos = self.world.true_pos_m if self.world is not None else None
        trace.record(cyc, self.n_coils, true_pos)
        if self.log:
            extra = getattr(self.controller, "log_values", None)
            values: dict[str, Any] | None = dict(extra()) if callable(extra) else None  # type: ignore[arg-type]  # now
            defer = getattr(self.log, "defer", None)
            if defer is not None:   # a background log builds the row in its writer thread
                defer(self._cycle_row, cyc, trace.true_pos_m[k].copy(), values)
            else:
                self.log.row(self._cycle_row(cyc, trace.true_pos_m[k], values))
        if self.world is not None:
            self.world.advance(cfg.period_s)
        return None

    # -- stop checks: each looks at one cycle and returns a Stop or None ------------------
    @staticmethod
    def _first_stop(checks: list[StopCheck], cyc: Cycle) -> Stop | None:
        for check in checks:
            stop = check(cyc)
            if stop is not None:
                return stop
        return None

    def check_ball_lost(self, cyc: Cycle) -> Stop | None:
        """BALL_LOST after `lost_frames_limit` consecutive camera frames without a detection."""
        if cyc.m.valid:
            self._lost = 0
            return None
        # count camera frames, not cycles: a loop faster than the camera sees a frame twice
        if cyc.m.t_s != self._last_frame_t:
            self._lost += 1
            self._last_frame_t = cyc.m.t_s
        if self._lost >= self.config.lost_frames_limit:
            return Stop(StopReason.BALL_LOST, {"n": self._lost})
        return None

    def check_out_of_workspace(self, cyc: Cycle) -> Stop | None:
        """OUT_OF_WORKSPACE when a valid estimate is outside the box by more than the margin."""
        if not cyc.m.valid:
            return None
        pos = cyc.m.pos_m
        # plain floats: two numpy reductions on three values cost more than the comparisons (and
        # a loop less than a generator's set-up)
        for p, (lo, hi) in zip(pos.tolist(), self._bounds, strict=True):
            if not lo <= p <= hi:
                return Stop(StopReason.OUT_OF_WORKSPACE, {"pos_mm": np.round(pos * 1e3, 1).tolist()})
        return None

    def check_action_finite(self, cyc: Cycle) -> Stop | None:
        """POLICY_NAN when the controller's action has the wrong shape or a NaN/inf in it."""
        action = cyc.action
        if action is None or action.shape != (self.n_coils,) or not all(map(math.isfinite, action.tolist())):
            return Stop(StopReason.POLICY_NAN, {"action": None if action is None else action.tolist()})
        return None

    def check_link(self, cyc: Cycle) -> Stop | None:
        """After a failed send: FIRMWARE_FAULT if the board latched one, else SERIAL_ERROR unless the
        link comes back within `reconnect_timeout_s` (then the cycle goes on without telemetry)."""
        if cyc.send_error is None:
            return None
        flags = int(getattr(self.link, "faults", 0) or 0)
        if flags:
            return Stop(StopReason.FIRMWARE_FAULT, {"detail": ", ".join(self._decode(flags))})
        if not self._recover_link(cyc.send_error):
            return Stop(StopReason.SERIAL_ERROR, {"detail": str(cyc.send_error)})
        cyc.telem = None
        return None

    def check_firmware_fault(self, cyc: Cycle) -> Stop | None:
        """FIRMWARE_FAULT when the telemetry answering this cycle reports a fault flag."""
        faults = self._fault_names(cyc.telem)
        if faults:
            return Stop(StopReason.FIRMWARE_FAULT, {"detail": ", ".join(faults)})
        return None

    def check_duty_mismatch(self, cyc: Cycle) -> Stop | None:
        """DUTY_MISMATCH when the board reports applied duties no frame of this host explains
        (another writer on the port, a replayed frame, a board that reset): the link's cross-check."""
        value = getattr(self.link, "duty_mismatch", None)
        if isinstance(value, str) and value:
            return Stop(StopReason.DUTY_MISMATCH, {"detail": value})
        return None

    def check_link_stall(self, cyc: Cycle) -> Stop | None:
        """LINK_STALL when, on the wall clock, the board has confirmed none of this host's frames
        for config.link_stall_s (the link's `unconfirmed_s`): it stopped answering or fell behind."""
        cfg = self.config
        if not cfg.realtime or cfg.lockstep:
            return None
        if cyc.k == 0:
            # Frames still pending at the first send are from before this loop drove the board (a
            # clear_fault's, a handshake's), as old as the start-up work (the hold currents, the
            # CPU debt slept off: ~0.5 s). An answer to one of this loop's frames clears them, but
            # at 1 ms it may come cycles later: until then the stall counts from the first send.
            self._t_first_send = time.monotonic()   # the link's clock (unconfirmed_s)
            return None
        age = getattr(self.link, "unconfirmed_s", None)
        if isinstance(age, float) and self._t_first_send is not None:
            age = min(age, time.monotonic() - self._t_first_send)
        if isinstance(age, float) and age > cfg.link_stall_s:
            return Stop(StopReason.LINK_STALL, {"detail": (
                f"the board has confirmed none of the frames sent in the last {age * 1e3:.0f} ms (limit "
                f"{cfg.link_stall_s * 1e3:.0f} ms): it stopped answering, or it is that far behind this host "
                "(a simulated board slower than the wall clock, a stalled serial path)")})
        return None

    def _log_link_stats(self) -> None:
        """The link's counters and round trips as one event row (JSON), before the stop row."""
        import dataclasses
        import json

        stats = getattr(self.link, "link_stats", None)
        if stats is None or self.log is None:
            return
        try:
            snap = stats()
        except Exception:   # statistics must never hide how the run ended
            return
        self.log.event("link_stats", detail=json.dumps(dataclasses.asdict(snap)))

    # -- helpers --------------------------------------------------------------------------
    def _initial_previous_action(self, pos_m: np.ndarray | None) -> np.ndarray:
        """As the envs start an episode: the duty that holds the ball where it is first seen."""
        from pentabot.model.field import hold_currents

        if pos_m is None:
            return np.zeros(self.n_coils)
        hold, _ = hold_currents(np.asarray(pos_m, float)[None, :], self.scenario)
        return initial_previous_action(self.controller, self.scenario, pos_m, hold[0])

    def _handover(self, pos_m: np.ndarray | None) -> None:
        """Tell the controller the duties holding the ball when it takes over (config.handover_duty), as the
        currents they drive on its own rig (handover_current_a)."""
        duty = self.config.handover_duty
        handover = getattr(self.controller, "handover", None)
        if duty is None or pos_m is None or not callable(handover):
            return
        current_a = handover_current_a(np.asarray(duty, float), self.scenario)
        handover(np.asarray(pos_m, float).copy(), current_a)
        if self.log:
            self.log.event("handover", detail=f"current_a={np.round(current_a, 4).tolist()}")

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
        # no fault flag set (every cycle but the last): no names to look up
        if telem is None or getattr(telem, "faults", None) == 0:
            return []
        names = getattr(telem, "fault_names", None)
        if callable(names):
            return [str(n) for n in names()]  # pyright: ignore[reportGeneralTypeIssues]
        flags = int(getattr(telem, "faults", 0) or 0)
        return ControlLoop._decode(flags) if flags else []

    def _cycle_row(self, cyc: Cycle, true_pos: np.ndarray, extra: dict[str, Any] | None) -> dict[str, Any]:
        """The telemetry row of one cycle; `extra`: the controller's own values at that cycle."""
        m, telem = cyc.m, cyc.telem
        ax = "xyz" if self.dim == 3 else "xy"
        row: dict[str, Any] = {"cycle": cyc.k, "t_s": cyc.t_s, "t_capture": m.t_capture, "t_detect": m.t_detect,
                               "t_estimate": m.t_estimate, "t_observe": cyc.t_observe, "t_infer": cyc.t_infer,
                               "t_send": cyc.t_send, "valid": int(m.valid)}
        for i, a in enumerate(ax):
            row[f"pos_{a}_m"] = float(m.pos_m[i])
            row[f"vel_{a}_m_s"] = float(m.vel_m_s[i])
            row[f"target_{a}_m"] = float(cyc.target[i])
            row[f"true_pos_{a}_m"] = float(true_pos[i])
        for i, v in enumerate(cyc.obs if cyc.obs is not None else ()):
            row[f"obs_{i}"] = float(v)
        for i, v in enumerate(cyc.action if cyc.action is not None else ()):
            row[f"action_{i}"] = float(v)
        for i, v in enumerate(cyc.duties5):
            row[f"duty_{i}"] = float(v)
        if telem is not None:
            values = telemetry_values(telem)  # one value per column: fw_applied_0 ... fw_applied_4
            for f in self.telemetry_fields:
                row[f"fw_{f}"] = values.get(f, "")
        if extra:
            row.update(extra)   # the controller's own columns
        return row

