"""A small Python client of the daemon's API (stdlib only), and `spawned_daemon`: the daemon
as a child process on the firmware emulator and the simulated camera (tests, soak, demos).

    with spawned_daemon(tmp_path) as (client, emu, proc):
        client.take_control("me")
        client.post("/api/run/start", {"hold_m": [0.0, -0.07]})
        client.estop()
        t_s, duty = emu.applied_duties()      # the coils as the emulated board drives them
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from pentabot.errors import PentabotError


class ApiError(PentabotError):
    """The daemon answered a request with an error status."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(f"{status}: {message}")
        self.status = status
        self.message = message


class DaemonClient:
    """Calls the daemon's HTTP API; `control` is sent once taken (take_control)."""

    def __init__(self, base_url: str, token: str | None = None, timeout_s: float = 10.0) -> None:
        self.base_url = base_url.rstrip("/")
        self.token = token
        self.control: str | None = None
        self.timeout_s = timeout_s

    def request(self, method: str, path: str, body: Any = None, raw: bytes | None = None,
                headers: dict[str, str] | None = None) -> tuple[int, Any]:
        """(status, decoded JSON or bytes); never raises for an HTTP error status."""
        data = raw if raw is not None else (json.dumps(body).encode() if body is not None else None)
        req = urllib.request.Request(self.base_url + path, data=data, method=method)
        req.add_header("Content-Type", "application/json")
        if self.token:
            req.add_header("Authorization", f"Bearer {self.token}")
        if self.control:
            req.add_header("X-Pentabot-Control", self.control)
        for k, v in (headers or {}).items():
            req.add_header(k, v)
        try:
            with urllib.request.urlopen(req, timeout=self.timeout_s) as res:
                status, payload, ctype = res.status, res.read(), res.headers.get("Content-Type", "")
        except urllib.error.HTTPError as err:
            status, payload, ctype = err.code, err.read(), err.headers.get("Content-Type", "")
        if "json" in ctype:
            return status, json.loads(payload or b"{}")
        return status, payload

    def call(self, method: str, path: str, body: Any = None) -> Any:
        """The decoded answer; ApiError for a 4xx/5xx."""
        status, data = self.request(method, path, body)
        if status >= 400:
            raise ApiError(status, data.get("error", "") if isinstance(data, dict) else str(data))
        return data

    def get(self, path: str) -> Any:
        return self.call("GET", path)

    def post(self, path: str, body: Any = None) -> Any:
        return self.call("POST", path, body)

    def status(self) -> dict[str, Any]:
        return self.get("/api/status")

    def take_control(self, client: str = "python") -> str:
        token = str(self.post("/api/control", {"client": client})["control"])
        self.control = token
        return token

    def estop(self) -> dict[str, Any]:
        return self.post("/api/estop")

    def wait_for(self, predicate: Any, timeout_s: float = 10.0, what: str = "condition",
                 poll_s: float = 0.05) -> dict[str, Any]:
        """Poll /api/status until predicate(status) holds; the status, or TimeoutError."""
        deadline = time.monotonic() + timeout_s
        st: dict[str, Any] = {}
        while time.monotonic() < deadline:
            st = self.status()
            if predicate(st):
                return st
            time.sleep(poll_s)
        raise TimeoutError(f"daemon: no {what} within {timeout_s} s (state {st.get('state')!r}, run {st.get('run')})")


def free_port() -> int:
    """A free TCP port on 127.0.0.1."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def spawned_daemon(log_dir: str | Path, extra_args: tuple[str, ...] = (), start_timeout_s: float = 60.0,
                   emulator: Any = None) -> Iterator[tuple[DaemonClient, Any, subprocess.Popen[bytes]]]:
    """`pentabot daemon --camera sim` as a child process on a fresh firmware emulator.

    Yields (client, emulator, process). The daemon is stopped with SIGTERM on the way out
    (its output is in log_dir/daemon.log).
    """
    from pentabot.firmware.emulator import EmulatorProcess

    log_dir = Path(log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    port = free_port()
    with contextlib.ExitStack() as stack:
        emu = emulator if emulator is not None else stack.enter_context(EmulatorProcess())
        out = stack.enter_context((log_dir / "daemon.log").open("wb"))
        argv = [sys.executable, "-m", "pentabot.cli", "daemon", "--port", emu.port, "--camera", "sim",
                "--http-port", str(port), "--log-dir", str(log_dir / "runs"), *extra_args]
        proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, env=dict(os.environ))
        client = DaemonClient(f"http://127.0.0.1:{port}")
        try:
            deadline = time.monotonic() + start_timeout_s
            while True:
                if proc.poll() is not None:
                    raise PentabotError(f"the daemon exited ({proc.returncode}): "
                                        f"{(log_dir / 'daemon.log').read_text()[-2000:]}")
                try:
                    if client.status()["board"]["connected"]:
                        break
                except (OSError, ApiError):
                    pass
                if time.monotonic() > deadline:
                    raise PentabotError(f"the daemon did not come up within {start_timeout_s} s")
                time.sleep(0.2)
            yield client, emu, proc
        finally:
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
