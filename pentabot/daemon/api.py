"""The daemon's local API (Starlette): HTTP for requests, WebSockets for the live streams,
and the dashboard's static files.

Every bad request is answered 4xx with {"error": "..."} and changes nothing (the service
validates before it acts). Requests that change something need the control lease
(header X-Pentabot-Control, from POST /api/control); the others (status, streams) are open
to every watcher, and so is the emergency stop, which is handled on the event loop itself
so that no queue of other requests can delay it. With a token configured (needed to bind
anything but 127.0.0.1) every request but the emergency stop must carry it
(`Authorization: Bearer TOKEN`, or `?token=TOKEN` for the browser's page and WebSockets).
"""

from __future__ import annotations

import asyncio
import hmac
import json
import logging
import math
from pathlib import Path
from typing import Any
from collections.abc import Awaitable, Callable

from starlette.applications import Starlette
from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from pentabot.daemon.service import Daemon, RequestError

log = logging.getLogger(__name__)

STATIC = Path(__file__).with_name("static")
CONTROL_HEADER = "x-pentabot-control"
TELEMETRY_HZ = 25.0
CAMERA_HZ = 15.0

# method, path, needs control, what it does (GET /api lists these)
ENDPOINTS: list[tuple[str, str, bool, str]] = [
    ("GET", "/api", False, "this list"),
    ("GET", "/api/status", False, "board identify, counters, faults, camera, controller, run, control lease"),
    ("GET", "/api/live", False, "the latest sample: ball, target (m and px), duties, faults"),
    ("GET", "/api/camera.jpg", False, "the latest camera frame (JPEG)"),
    ("POST", "/api/control", False, "take control {client}: answers {control} to send as X-Pentabot-Control "
     "(sent with it: renews the lease)"),
    ("DELETE", "/api/control", True, "give control back"),
    ("POST", "/api/connect", True, "(re)connect the board {port?}; coils zeroed"),
    ("POST", "/api/disconnect", True, "coils off, close the board's port"),
    ("POST", "/api/load", True, "load a controller {controller: pid | model | policy name | .onnx path}"),
    ("POST", "/api/run/start", True, "start a run {targets | path | hold_m, duration_s?}: energizes the coils"),
    ("POST", "/api/run/stop", True, "stop the run: coils off, nothing latched"),
    ("POST", "/api/target", True, "move the target live {target_m: [x, y]} or {pixel: [u, v]}"),
    ("POST", "/api/clear_fault", True, "clear the board's latched faults (coils stay off)"),
    ("POST", "/api/estop", False, "emergency stop: coils off and latched, from any client, first in line"),
    ("WS", "/ws/telemetry", False, f"live samples as JSON, {TELEMETRY_HZ:.0f} Hz, and status once a second"),
    ("WS", "/ws/camera", False, f"camera frames as binary JPEG messages, up to {CAMERA_HZ:.0f} Hz"),
]


def json_safe(value: Any) -> Any:
    """Plain JSON of a status value: NaN and inf become null, numpy scalars and tuples plain."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


class SafeJSONResponse(JSONResponse):
    def render(self, content: Any) -> bytes:
        return super().render(json_safe(content))


def _error(status: int, message: str) -> JSONResponse:
    return JSONResponse({"error": message}, status_code=status)


async def _body(request: Request) -> dict[str, Any]:
    raw = await request.body()
    if not raw.strip():
        return {}
    try:
        data = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise RequestError(400, f"the body is not JSON: {exc}") from None
    if not isinstance(data, dict):
        raise RequestError(400, f"the body must be a JSON object, got {type(data).__name__}")
    return data


def create_app(daemon: Daemon, token: str | None = None) -> Starlette:
    """The ASGI app serving `daemon` (token: required on every request but the e-stop)."""

    def authorized(scope_headers: Any, query: Any) -> bool:
        if not token:
            return True
        given = query.get("token") or ""
        auth = scope_headers.get("authorization", "")
        if auth.lower().startswith("bearer "):
            given = auth[7:].strip()
        return hmac.compare_digest(given.encode(), token.encode())

    def endpoint(fn: Callable[[dict[str, Any], str | None], Any], control: bool = False,
                 keys: tuple[str, ...] | None = ()) -> Callable[[Request], Awaitable[Response]]:
        async def handler(request: Request) -> Response:
            if not authorized(request.headers, request.query_params):
                return _error(401, "this daemon needs its token: Authorization: Bearer TOKEN (or ?token=TOKEN)")
            try:
                body = await _body(request) if request.method in ("POST", "DELETE") else {}
                if keys is not None:
                    extra = sorted(set(body) - set(keys))
                    if extra:
                        raise RequestError(400, f"unknown key(s) {extra}" + (f"; this takes {list(keys)}" if keys
                                                                              else "; this takes no body"))
                if control:
                    daemon.check_control(request.headers.get(CONTROL_HEADER))
                result = await run_in_threadpool(fn, body, request.headers.get(CONTROL_HEADER))
            except RequestError as exc:
                return _error(exc.status, str(exc))
            if isinstance(result, Response):
                return result
            return SafeJSONResponse(result if result is not None else {"ok": True})

        return handler

    def take_control(body: dict[str, Any], held: str | None) -> dict[str, Any]:
        client = body.get("client", "client")
        if not isinstance(client, str):
            raise RequestError(400, "'client' must be a string (a name others see)")
        lease = daemon.acquire(client, held)
        return {"control": lease.token, "client": lease.client, "lease_s": daemon.config.lease_s,
                "header": "X-Pentabot-Control"}

    def camera_jpg(*_: Any) -> Response:
        got = daemon.frame_jpeg()
        if got is None:
            raise RequestError(404, "no camera frame yet")
        return Response(got[1], media_type="image/jpeg", headers={"X-Frame-Index": str(got[0]),
                                                                   "Cache-Control": "no-store"})

    def connect(body: dict[str, Any], _: str | None) -> Any:
        port = body.get("port")
        if port is not None and not isinstance(port, str):
            raise RequestError(400, "'port' must be a string such as /dev/ttyACM0")
        return daemon.connect(port)

    def load(body: dict[str, Any], _: str | None) -> Any:
        if "controller" not in body:
            raise RequestError(400, "missing 'controller': pid, model, a shipped policy's name or an .onnx path")
        return daemon.load(body["controller"])

    async def estop(request: Request) -> Response:
        # no token, no lease, no thread pool: whoever can reach the daemon can switch the coils off
        client = request.client.host if request.client else "?"
        name = request.headers.get("x-pentabot-client", "")
        return SafeJSONResponse(daemon.estop(f"{name}@{client}" if name else client))

    async def index(request: Request) -> Response:
        if not authorized(request.headers, request.query_params):
            return _error(401, "this daemon needs its token: open /?token=TOKEN")
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    async def telemetry_ws(ws: WebSocket) -> None:
        if not authorized(ws.headers, ws.query_params):
            await ws.close(code=4401)
            return
        await ws.accept()
        last_seq, tick = -1, 0
        try:
            while True:
                if tick % int(TELEMETRY_HZ) == 0:
                    await ws.send_json(json_safe({"type": "status", **daemon.status()}))
                live = daemon.live()
                if live["seq"] != last_seq or tick % 5 == 0:
                    last_seq = live["seq"]
                    await ws.send_json(json_safe({"type": "live", **live}))
                tick += 1
                await asyncio.sleep(1.0 / TELEMETRY_HZ)
        except (WebSocketDisconnect, RuntimeError, ConnectionError):
            return

    async def camera_ws(ws: WebSocket) -> None:
        if not authorized(ws.headers, ws.query_params):
            await ws.close(code=4401)
            return
        await ws.accept()
        last = None
        try:
            while True:
                got = await run_in_threadpool(daemon.frame_jpeg)
                if got is not None and got[0] != last:
                    last = got[0]
                    await ws.send_bytes(got[1])
                await asyncio.sleep(1.0 / CAMERA_HZ)
        except (WebSocketDisconnect, RuntimeError, ConnectionError):
            return

    def listing(*_: Any) -> Any:
        return {"endpoints": [{"method": m, "path": p, "needs_control": c, "does": d} for m, p, c, d in ENDPOINTS]}

    routes = [
        Route("/", index),
        Route("/api", endpoint(listing), methods=["GET"]),
        Route("/api/status", endpoint(lambda *_: daemon.status()), methods=["GET"]),
        Route("/api/live", endpoint(lambda *_: daemon.live()), methods=["GET"]),
        Route("/api/camera.jpg", endpoint(camera_jpg), methods=["GET"]),
        Route("/api/control", endpoint(take_control, keys=("client",)), methods=["POST"]),
        Route("/api/control", endpoint(lambda *_: daemon.release(), control=True),
              methods=["DELETE"]),
        Route("/api/connect", endpoint(connect, control=True, keys=("port",)), methods=["POST"]),
        Route("/api/disconnect", endpoint(lambda *_: daemon.disconnect(), control=True), methods=["POST"]),
        Route("/api/load", endpoint(load, control=True, keys=("controller",)), methods=["POST"]),
        Route("/api/run/start", endpoint(lambda b, _: daemon.start(b), control=True, keys=None), methods=["POST"]),
        Route("/api/run/stop", endpoint(lambda *_: daemon.stop(), control=True), methods=["POST"]),
        Route("/api/target", endpoint(lambda b, _: daemon.set_target(b.get("target_m"), b.get("pixel")), control=True,
                                      keys=("target_m", "pixel")), methods=["POST"]),
        Route("/api/clear_fault", endpoint(lambda *_: daemon.clear_fault(), control=True), methods=["POST"]),
        Route("/api/estop", estop, methods=["POST"]),
        WebSocketRoute("/ws/telemetry", telemetry_ws),
        WebSocketRoute("/ws/camera", camera_ws),
        Mount("/static", StaticFiles(directory=STATIC), name="static"),
    ]

    async def not_found(request: Request, exc: Exception) -> Response:
        return _error(404, f"no such endpoint: {request.method} {request.url.path} (GET /api lists them)")

    async def not_allowed(request: Request, exc: Exception) -> Response:
        return _error(405, f"{request.method} is not allowed on {request.url.path} (GET /api lists the endpoints)")

    return Starlette(routes=routes, exception_handlers={404: not_found, 405: not_allowed})
