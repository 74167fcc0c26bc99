"""The daemon's core: one long-lived owner of the board and the camera, driving the host's
control loop (pentabot.host.control_loop) on request and keeping the coils off otherwise.

Thread model: the API calls these methods from its worker threads. State-changing requests
are serialised by one lock and validate everything before they change anything; the
emergency stop takes no lock at all (it must never wait behind a slow request): it asks the
loop to stop and sends emergency_stop straight through the link, whose writes are
thread-safe. One run thread runs ControlLoop.run(); one monitor thread reads the camera
while no run owns it and polls the board's telemetry for the counters.

Nothing but start() puts a duty on a coil: connect() zeroes them, the rest only read,
stop, or clear a latched fault (which leaves the coils off until the next set_duties).
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pentabot import protocol as proto
from pentabot.errors import PentabotError
from pentabot.daemon.rig import workspace_outline_px
from pentabot.host.control_loop import ControlLoop, LoopConfig, LoopResult
from pentabot.host.estimator import VisionPipeline
from pentabot.host.link import fault_names, reset_cause_names
from pentabot.host.run_log import RunLog
from pentabot.host.safety import coils_off
from pentabot.host.session import open_log, telemetry_fields
from pentabot.host.targets_file import check_point, path_from_dict, targets_from_dict
from pentabot.model.observation import ObservationBuilder

log = logging.getLogger(__name__)

MAX_RUN_S = 1800.0      # the loop keeps per-cycle traces in memory: a run has an end
DEFAULT_HOLD_S = 300.0  # a run with no targets holds the (live) target this long
IDLE_FRAME_S = 0.1      # monitor: camera frame while idle (10 Hz)
TELEMETRY_POLL_S = 0.5  # monitor: board counters while idle


class RequestError(PentabotError):
    """A request the daemon refuses; `status` is the HTTP status the API answers with."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status


@dataclass
class Plan:
    """What a run does: the schedule, its length, and a line saying what it is."""

    target_at: Callable[[float], np.ndarray]
    duration_s: float
    describe: str


@dataclass
class Run:
    """The run in progress (or the last one)."""

    id: str
    plan: Plan
    loop: ControlLoop
    log: RunLog
    camera: Any
    thread: threading.Thread
    started_unix_s: float
    live_target_m: np.ndarray | None = None
    result: LoopResult | None = None
    error: str = ""
    estopped: bool = False
    stop_requested: bool = False
    ended_unix_s: float | None = None
    last_frame_logged_s: float = 0.0


@dataclass
class Lease:
    """Who controls the daemon (one client at a time; the others watch)."""

    token: str
    client: str
    expires_monotonic_s: float


@dataclass
class DaemonConfig:
    """Settings of the daemon (the command line's)."""

    port: str | None = None
    baud: int = 115200
    controller: str = "model"
    log_dir: Path = Path("out/daemon")
    lost_frames: int = 10
    reconnect_s: float = 2.0
    lease_s: float = 15.0
    log_frames_hz: float = 2.0   # camera frames into the MCAP (0: none)
    mcap: bool = True
    extra: dict[str, Any] = field(default_factory=dict)


class Daemon:
    """See the module docstring."""

    def __init__(self, rig: Any, config: DaemonConfig, make_controller: Callable[[str, Any], Any]) -> None:
        self.rig = rig
        self.scenario = rig.scenario
        self.config = config
        self._make_controller = make_controller
        self._lock = threading.RLock()
        self._closing = threading.Event()
        self.link: Any = None
        self.link_error = ""
        self.controller: Any = None
        self.controller_spec = ""
        self.run: Run | None = None
        self.runs = 0
        self.lease: Lease | None = None
        self.estops: list[dict[str, Any]] = []
        self._estop_count = 0
        self.pending_target_m = np.asarray(self.scenario.workspace_center_m, float).copy()
        self.latest_row: dict[str, Any] = {}
        self.row_seq = 0
        self._idle_camera = _IdleCamera(rig)
        self._idle_vision = VisionPipeline(self._idle_camera, rig.calibration, self.scenario)
        self.idle_pos_m: np.ndarray | None = None
        self._monitor = threading.Thread(target=self._monitor_main, name="daemon-monitor", daemon=True)
        self.started_unix_s = time.time()
        self.load(config.controller)

    # -- lifecycle -------------------------------------------------------------------------
    def start_background(self) -> None:
        """Start the monitor; connect to the configured board (a failure is reported in status)."""
        if self.config.port:
            try:
                self.connect(self.config.port)
            except RequestError as exc:
                self.link_error = str(exc)
                log.warning("%s", exc)
        self._monitor.start()

    def close(self) -> None:
        """Stop any run (coils off), close the link and the camera."""
        self._closing.set()
        run = self.run
        if run is not None and run.thread.is_alive():
            run.loop.request_stop()
            run.thread.join(timeout=5)
        with self._lock:
            if self.link is not None:
                coils_off(self.link)
                self.link.close()
                self.link = None
        if self._monitor.is_alive():
            self._monitor.join(timeout=2)
        self.rig.close()

    # -- control lease ---------------------------------------------------------------------
    def acquire(self, client: str, token: str | None = None) -> Lease:
        """Take control if nobody holds it (or the holder's lease ran out); the holder's own
        token renews its lease."""
        client = str(client or "client")[:64]
        with self._lock:
            now = time.monotonic()
            if self.lease is not None and token and token == self.lease.token:
                self.lease.expires_monotonic_s = now + self.config.lease_s
                return self.lease
            if self.lease is not None and self.lease.expires_monotonic_s > now:
                left = self.lease.expires_monotonic_s - now
                raise RequestError(409, f"{self.lease.client!r} controls the daemon (lease ends in {left:.0f} s "
                                        "unless renewed); watch, or ask them to release it")
            self.lease = Lease(uuid.uuid4().hex, client, now + self.config.lease_s)
            return self.lease

    def check_control(self, token: str | None) -> Lease:
        """The caller's lease, renewed; RequestError(403) when the caller does not hold control."""
        now = time.monotonic()
        lease = self.lease
        if lease is None or lease.expires_monotonic_s <= now:
            raise RequestError(403, "nobody controls the daemon: take control first (POST /api/control)")
        if not token or token != lease.token:
            raise RequestError(403, f"{lease.client!r} controls the daemon; you can watch (POST /api/control "
                                    "once they release it)")
        lease.expires_monotonic_s = now + self.config.lease_s
        return lease

    def release(self) -> None:
        """Give control back (the API checked that the caller holds it)."""
        with self._lock:
            self.lease = None

    # -- board ------------------------------------------------------------------------------
    def connect(self, port: str | None = None) -> dict[str, Any]:
        """(Re)connect to the board; the coils are zeroed. Refused while a run goes on."""
        port = port or self.config.port
        if not port:
            raise RequestError(400, "no port: pass {\"port\": \"/dev/ttyACM0\"} (or start the daemon with --port)")
        with self._lock:
            self._refuse_while_running("reconnect the board")
            old = self.link
            same = old is not None and str(port) == self.config.port
            if old is not None and same:  # a reconnect: the port can be open only once
                self.link = None
                coils_off(old)
                old.close()
            try:
                link = self.rig.open_link(str(port), self.config.baud, self.config.reconnect_s)
            except Exception as exc:  # PentabotError, or pyserial and OS errors of a misbehaving port
                if old is None or same:
                    self.link_error = str(exc)
                raise RequestError(409, f"cannot connect to {port}: {exc}") from None
            if old is not None and not same:  # another board: the old one is let go only now
                coils_off(old)
                old.close()
            self.link, self.link_error = link, ""
            self.config.port = str(port)
            return self.board_status()

    def disconnect(self) -> None:
        with self._lock:
            self._refuse_while_running("disconnect the board")
            if self.link is None:
                raise RequestError(409, "no board connected")
            coils_off(self.link)
            self.link.close()
            self.link = None

    def clear_fault(self) -> dict[str, Any]:
        """Clear the board's latched faults (the coils stay off until a run starts)."""
        with self._lock:
            self._refuse_while_running("clear a fault")
            link = self._need_link()
            try:
                ack = link.clear_fault()
                link.wait_telemetry(0.5, request=True)  # the counters and duties as they are now
            except Exception as exc:
                raise RequestError(409, f"the board did not clear its faults: {exc}") from None
            return {"faults": fault_names(int(ack.faults))}

    # -- controller ------------------------------------------------------------------------
    def load(self, spec: str) -> dict[str, Any]:
        """Load a policy (.onnx, a shipped name) or a baseline (pid, model), checked against the
        scenario as `pentabot run` checks it. Refused while a run goes on."""
        if not isinstance(spec, str) or not spec.strip():
            raise RequestError(400, "controller must be 'pid', 'model', a shipped policy's name or an .onnx path")
        with self._lock:
            self._refuse_while_running("load a controller")
            try:
                controller = self._make_controller(spec.strip(), self.scenario)
            except PentabotError as exc:
                raise RequestError(400, str(exc)) from None
            self.controller, self.controller_spec = controller, spec.strip()
            return {"controller": controller.name, "spec": self.controller_spec}

    # -- runs ------------------------------------------------------------------------------
    def plan(self, body: dict[str, Any]) -> Plan:
        """A run's schedule from a request: targets, a path, or a held (live) target."""
        body = dict(body or {})
        duration = body.pop("duration_s", None)
        if duration is not None and (isinstance(duration, bool) or not isinstance(duration, (int, float))
                                     or not 0 < float(duration) <= MAX_RUN_S):
            raise RequestError(400, f"duration_s must be a number in (0, {MAX_RUN_S:.0f}] s, got {duration!r}")
        kinds = [k for k in ("targets", "path", "hold_m") if k in body]
        unknown = sorted(set(body) - {"targets", "path", "hold_m"})
        if unknown:
            raise RequestError(400, f"unknown key(s) {unknown}: a run takes 'targets' {{targets_m, dwell_s}}, "
                                    "'path' {waypoints_m, leg_s, laps}, or 'hold_m' [x, y], and 'duration_s'")
        if len(kinds) > 1:
            raise RequestError(400, f"give one of 'targets', 'path' or 'hold_m', not {kinds}")
        try:
            if kinds == ["targets"]:
                target_at, length = targets_from_dict(_table(body["targets"], "targets"), self.scenario, "targets")
                what = f"{len(body['targets'].get('targets_m', []))} targets"
            elif kinds == ["path"]:
                target_at, length = path_from_dict(_table(body["path"], "path"), self.scenario, "path")
                what = "path"
            else:
                hold = check_point(body.get("hold_m", self.pending_target_m.tolist()), self.scenario, "hold_m")
                target_at, length = (lambda t, p=hold: p), DEFAULT_HOLD_S
                what = f"hold {np.round(hold * 1e3, 1).tolist()} mm"
        except PentabotError as exc:
            raise RequestError(400, str(exc)) from None
        length = float(duration) if duration is not None else min(length, MAX_RUN_S)
        return Plan(target_at, length, what)

    def start(self, body: dict[str, Any]) -> dict[str, Any] | None:
        """Start a run: the only request that energizes coils."""
        plan = self.plan(body)
        with self._lock:
            self._refuse_while_running("start a run")
            link = self._need_link()
            if self.controller is None:
                raise RequestError(409, "no controller loaded: POST /api/load")
            camera, vision, world = self.rig.new_run(link)
            if hasattr(vision, "set_controller"):   # a policy is fed by the estimator it was trained with
                vision.set_controller(self.controller)
            estops_before = self._estop_count
            try:
                link.prepare_to_drive()  # a latched fault other than a stale watchdog trip refuses
            except Exception as exc:
                if isinstance(exc, PentabotError):
                    raise RequestError(409, f"{exc}; look at the rig, then POST /api/clear_fault") from None
                raise RequestError(409, f"the board is not ready: {exc}") from None
            self.runs += 1
            run_id = time.strftime("%Y%m%d-%H%M%S") + f"-{self.runs}"
            scn = self.scenario
            run_log = open_log(self.config.log_dir / run_id / "telemetry.csv", scn, self.controller,
                               ObservationBuilder(scn).obs_dim, mcap=self.config.mcap, port=self.config.port,
                               camera=self.rig.camera_spec, firmware=str(link.identity), run=plan.describe,
                               source="daemon")
            loop_cfg = LoopConfig(period_s=scn.control_period_s, duration_s=plan.duration_s,
                                  lost_frames_limit=self.config.lost_frames, realtime=self.rig.realtime,
                                  lockstep=self.rig.simulated, reconnect_timeout_s=self.config.reconnect_s)
            holder: dict[str, Run] = {}

            def target_at(t_s: float) -> np.ndarray:
                live = holder["run"].live_target_m
                return live if live is not None else plan.target_at(t_s)

            loop = ControlLoop(scn, vision, self.controller, link, target_at, loop_cfg, log=run_log, world=world,
                               telemetry_fields=telemetry_fields())
            run_log.add_listener(self._on_row)
            thread = threading.Thread(target=self._run_main, name=f"daemon-run-{run_id}", daemon=True)
            run = Run(run_id, plan, loop, run_log, camera, thread, time.time())
            holder["run"] = run
            self.latest_row = {}
            self.run = run
            try:
                # The last stop's zero duties armed the board's watchdog: disarm it (nothing else is
                # latched: prepare_to_drive checked), or it trips before a slow first cycle.
                link.clear_fault()
            except Exception as exc:
                run_log.close()
                self.run = None
                raise RequestError(409, f"the board is not ready: {exc}") from None
            if self._estop_count != estops_before:  # an e-stop came in meanwhile: it wins
                with contextlib.suppress(Exception):
                    link.emergency_stop()
                run_log.event("stop", detail="emergency_stop: refused to start, an emergency stop came in")
                run_log.close()
                self.run = None
                raise RequestError(409, "an emergency stop came in while the run was starting: not started")
            thread.start()
            return self.run_status()

    def stop(self) -> dict[str, Any] | None:
        """Stop the run (coils off, nothing latched) and wait for it to end."""
        run = self.run
        if run is None or not run.thread.is_alive():
            raise RequestError(409, "no run in progress")
        run.stop_requested = True
        run.loop.request_stop()
        run.thread.join(timeout=5)
        return self.run_status()

    def set_target(self, target_m: Any = None, pixel: Any = None) -> dict[str, Any]:
        """Move the target live (or, with no run, set the one the next hold starts at)."""
        if (target_m is None) == (pixel is None):
            raise RequestError(400, "give either 'target_m': [x, y] or 'pixel': [u, v]")
        if pixel is not None:
            try:
                uv = np.asarray(pixel, dtype=float).reshape(2)
            except (TypeError, ValueError):
                raise RequestError(400, f"'pixel' must be [u, v] numbers, got {pixel!r}") from None
            if int(self.scenario.dim) != 2:
                raise RequestError(400, "a click picks a target only on a 2D rig: give 'target_m' [x, y, z]")
            world = self.rig.calibration.pixel_to_world([tuple(uv)])
            if world is None:
                raise RequestError(400, f"pixel {uv.tolist()} maps to no workspace position")
            target_m = world.tolist()
        try:
            point = check_point(target_m, self.scenario, "target_m")
        except PentabotError as exc:
            raise RequestError(400, str(exc)) from None
        run = self.run
        if run is not None and run.thread.is_alive():
            run.live_target_m = point
            run.log.event("target", detail=f"target_m={np.round(point, 5).tolist()}")
        self.pending_target_m = point
        return {"target_m": point.tolist(), "live": bool(run is not None and run.thread.is_alive())}

    def estop(self, client: str = "") -> dict[str, Any]:
        """Emergency stop: coils off now and latched, from any client, ahead of everything."""
        t0 = time.monotonic()
        self._estop_count += 1  # seen by a start in progress, which then refuses
        run = self.run
        if run is not None and run.thread.is_alive():
            run.estopped = True
            run.loop.request_stop()
        link = self.link
        acknowledged, detail = False, ""
        if link is None:
            detail = "no board connected: its watchdog keeps the coils off"
        else:
            try:
                link.emergency_stop()
                acknowledged = True
            except Exception as exc:
                detail = f"the board did not acknowledge ({exc}); its watchdog switches the coils off"
        took_ms = (time.monotonic() - t0) * 1e3
        entry = {"unix_s": time.time(), "client": client[:64], "acknowledged": acknowledged,
                 "ack_ms": round(took_ms, 2), "detail": detail}
        self.estops.append(entry)
        del self.estops[:-20]
        if run is not None:
            with contextlib.suppress(Exception):
                run.log.event("emergency_stop", detail=f"client={client[:64]} ack_ms={took_ms:.2f}")
        return entry

    # -- status ----------------------------------------------------------------------------
    def state(self) -> str:
        if self.run is not None and self.run.thread.is_alive():
            return "running"
        if self.link is None or not self.link.connected:
            return "disconnected"
        flags = int(self.link.faults)  # as last reported, by telemetry or by an ack
        # a lone comm_timeout is the idle board's watchdog doing its job (start clears it)
        return "fault" if flags & ~int(proto.FaultFlags.COMM_TIMEOUT) else "idle"

    def board_status(self) -> dict[str, Any]:
        link = self.link
        out: dict[str, Any] = {"port": self.config.port, "connected": False, "error": self.link_error}
        if link is None:
            return out
        out["connected"] = bool(link.connected)
        out["link_state"] = link.state
        ident = link.identity
        if ident is not None:
            out["identify"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(ident).items()}
            out["identify"]["reset_cause_names"] = reset_cause_names(int(getattr(ident, "reset_cause", 0)))
        sample = link.latest_telemetry()
        if sample is not None:
            m = sample.msg
            out["telemetry"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(m).items()}
            out["applied_duty"] = np.round(sample.applied_duty, 4).tolist()
            out["coils_off"] = bool(sample.coils_off)
            out["faults"] = fault_names(int(link.faults))
            out["telemetry_age_s"] = round(time.perf_counter() - sample.t_host_s, 3)
        out["link_stats"] = {k: v for k, v in vars(link.link_stats()).items() if isinstance(v, (int, float))}
        return out

    def run_status(self) -> dict[str, Any] | None:
        run = self.run
        if run is None:
            return None
        res = run.result
        out = {"id": run.id, "plan": run.plan.describe, "duration_s": run.plan.duration_s,
               "running": run.thread.is_alive(), "started_unix_s": run.started_unix_s,
               "ended_unix_s": run.ended_unix_s, "log_csv": str(run.log.path),
               "log_mcap": str(run.log.mcap_path) if run.log.mcap_path else None, "estopped": run.estopped,
               "live_target_m": None if run.live_target_m is None else run.live_target_m.tolist(),
               "cycles": int(self.latest_row.get("cycle", -1)) + 1 if run.thread.is_alive() else None}
        if res is not None:
            out.update(reason=res.reason.value, message=res.message, cycles=res.cycles)
            # the daemon stops the loop by its stop request (or, e-stop, by the board's latched
            # fault, whichever the loop sees first): say who asked
            if run.estopped:
                out.update(reason="emergency_stop", message=f"emergency stop (POST /api/estop); loop: {res.message}")
            elif res.reason.value == "signal" and run.stop_requested:
                out.update(reason="stopped", message="stopped on request (POST /api/run/stop)")
        if run.error:
            out["error"] = run.error
        return out

    def status(self) -> dict[str, Any]:
        scn = self.scenario
        lease = self.lease
        now = time.monotonic()
        return {
            "state": self.state(),
            "uptime_s": round(time.time() - self.started_unix_s, 1),
            "scenario": {"name": scn.name, "dim": int(scn.dim), "n_coils": int(scn.n_coils),
                         "period_s": scn.control_period_s,
                         "workspace_lo_m": np.asarray(scn.workspace_lo_m).tolist(),
                         "workspace_hi_m": np.asarray(scn.workspace_hi_m).tolist()},
            "board": self.board_status(),
            "camera": {"spec": self.rig.camera_spec, "simulated": self.rig.simulated,
                       "size": list(self.rig.calibration.image_size), "calibration": self.rig.calibration.method,
                       "workspace_px": workspace_outline_px(scn, self.rig.calibration)},
            "controller": {"name": getattr(self.controller, "name", None), "spec": self.controller_spec},
            "run": self.run_status(),
            "target_m": self.pending_target_m.tolist(),
            "control": None if lease is None or lease.expires_monotonic_s <= now else
            {"client": lease.client, "expires_in_s": round(lease.expires_monotonic_s - now, 1)},
            "estops": self.estops[-5:],
        }

    def live(self) -> dict[str, Any]:
        """The latest sample for the dashboard: ball, target (m and pixels), duties, faults."""
        row = self.latest_row
        running = self.run is not None and self.run.thread.is_alive()
        d = int(self.scenario.dim)
        ax = "xyz"[:d]
        pos = target = None
        if running and row:
            pos = [_f(row.get(f"pos_{a}_m")) for a in ax] if row.get("valid") else None
            target = [_f(row.get(f"target_{a}_m")) for a in ax]
        else:
            pos = None if self.idle_pos_m is None else self.idle_pos_m.tolist()
            target = self.pending_target_m.tolist()
        link = self.link
        sample = link.latest_telemetry() if link is not None else None
        applied = np.round(sample.applied_duty, 4).tolist() if sample is not None else None
        out = {"seq": self.row_seq, "running": running, "state": self.state(),
               "t_s": _f(row.get("t_s")) if running else None,
               "pos_m": pos, "target_m": target, "applied_duty": applied,
               "duty": [_f(row.get(f"duty_{i}")) for i in range(5)] if running and row else None,
               "faults": fault_names(int(link.faults)) if link is not None else [],
               "pos_px": self._px(pos), "target_px": self._px(target)}
        return out

    def frame_jpeg(self, quality: int = 75) -> tuple[int, bytes] | None:
        """The latest camera frame as JPEG (index, bytes), or None before the first."""
        import cv2

        run = self.run
        cam = run.camera if run is not None and run.thread.is_alive() else None
        frame = cam.latest if cam is not None else self._idle_camera.latest
        if frame is None:
            return None
        cached = getattr(self, "_jpeg_cache", None)
        key = (id(cam), frame.index)
        if cached is not None and cached[0] == key:
            return frame.index, cached[1]
        ok, buf = cv2.imencode(".jpg", frame.image, [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)])
        if not ok:
            return None
        self._jpeg_cache = (key, buf.tobytes())
        return frame.index, self._jpeg_cache[1]

    # -- internals -------------------------------------------------------------------------
    def _px(self, pos: Sequence[float | None] | None) -> list[float] | None:
        if pos is None or any(v is None for v in pos):
            return None
        return np.round(self.rig.calibration.world_to_pixel(np.asarray(pos, float)[None])[0], 1).tolist()

    def _need_link(self) -> Any:
        if self.link is None or not self.link.connected:
            raise RequestError(409, "no board connected: POST /api/connect")
        return self.link

    def _refuse_while_running(self, what: str) -> None:
        if self.run is not None and self.run.thread.is_alive():
            raise RequestError(409, f"cannot {what} while a run is in progress: stop it first (POST /api/run/stop)")

    def _on_row(self, row: dict[str, Any]) -> None:
        if not row.get("event"):
            self.latest_row = row
            self.row_seq += 1

    def _run_main(self) -> None:
        run = self.run
        assert run is not None
        try:
            run.result = run.loop.run()
        except Exception as exc:  # the loop switched the coils off on its way out
            run.error = f"{type(exc).__name__}: {exc}"
            log.exception("run %s failed", run.id)
        finally:
            run.ended_unix_s = time.time()
            with contextlib.suppress(Exception):
                run.log.close()

    def _monitor_main(self) -> None:
        next_poll = 0.0
        while not self._closing.wait(IDLE_FRAME_S):
            run = self.run
            running = run is not None and run.thread.is_alive()
            try:
                if running and run is not None:
                    self._log_frame(run)
                else:
                    m = self._idle_vision.measure()
                    self.idle_pos_m = m.pos_m.copy() if m.valid else None
                now = time.monotonic()
                link = self.link
                if not running and link is not None and link.connected and now >= next_poll:
                    next_poll = now + TELEMETRY_POLL_S
                    link.request_telemetry()
            except Exception as exc:  # a camera or link hiccup shows in status, never kills the monitor
                log.debug("monitor: %s", exc)

    def _log_frame(self, run: Run) -> None:
        hz = self.config.log_frames_hz
        if hz <= 0 or run.log.mcap is None:
            return
        now = time.monotonic()
        if now - run.last_frame_logged_s < 1.0 / hz:
            return
        run.last_frame_logged_s = now
        got = self.frame_jpeg(quality=60)
        frame = run.camera.latest
        if got is not None and frame is not None:
            run.log.frame(got[1], frame.t_capture_s)


class _IdleCamera:
    """The idle monitor's camera: the rig's idle frames (a CameraSource for VisionPipeline)."""

    def __init__(self, rig: Any) -> None:
        self.rig = rig
        self.size = tuple(rig.calibration.image_size)
        self.latest: Any = None

    def read(self) -> Any:
        self.latest = self.rig.idle_frame()
        return self.latest


def _table(value: Any, key: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise RequestError(400, f"'{key}' must be an object, got {type(value).__name__}")
    return value


def _f(value: Any) -> float | None:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if np.isfinite(v) else None


@contextlib.contextmanager
def running_daemon(daemon: Daemon) -> Iterator[Daemon]:
    """Start the daemon's background work and close it (coils off) on the way out."""
    daemon.start_background()
    try:
        yield daemon
    finally:
        daemon.close()
