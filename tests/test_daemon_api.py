"""The daemon's API contract, against `pentabot daemon --camera sim` on the firmware emulator:
every endpoint, bad requests (4xx, nothing changes), two clients (one controls, one watches),
the emergency stop from a watcher while the other client controls, and no coil energized by
any request but starting a run (checked in the emulator's applied duties)."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from pentabot.daemon.api import ENDPOINTS
from pentabot.daemon.client import DaemonClient, spawned_daemon

HIT: set[tuple[str, str]] = set()  # endpoints exercised, checked against the listing at the end


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    with spawned_daemon(tmp_path_factory.mktemp("daemon")) as (client, emu, proc):
        yield client, emu, proc


def _req(client: DaemonClient, method: str, path: str, body=None, raw=None):
    HIT.add((method, path))
    return client.request(method, path, body, raw=raw)


def _coils_never_driven(emu) -> bool:
    _, duties = emu.duty_history()
    return not np.any(duties)


def _coils_off(emu) -> bool:
    return not np.any(emu.applied_duties()[1])


def _cycles_over(n: int):
    return lambda s: bool(s["run"] and s["run"]["running"] and (s["run"]["cycles"] or 0) > n)


def _watcher(client: DaemonClient) -> DaemonClient:
    return DaemonClient(client.base_url)


def test_status_and_listing_before_anything(rig):
    client, emu, _ = rig
    status, listing = _req(client, "GET", "/api")
    assert status == 200 and {e["path"] for e in listing["endpoints"]} >= {"/api/status", "/api/estop"}
    status, st = _req(client, "GET", "/api/status")
    assert status == 200
    assert st["state"] == "idle"                       # comes up idle: nothing energized
    assert st["board"]["connected"] and st["board"]["identify"]["protocol_major"] >= 1
    assert "good_frames" in st["board"]["telemetry"]   # firmware counters
    assert st["camera"]["simulated"] and len(st["camera"]["workspace_px"]) == 4
    assert st["controller"]["name"] and st["run"] is None and st["control"] is None
    # the camera's first detection may come a little after the daemon answers: wait for it
    deadline = time.monotonic() + 10.0
    while True:
        status, live = _req(client, "GET", "/api/live")
        if live.get("pos_m") is not None or time.monotonic() > deadline:
            break
        time.sleep(0.05)
    assert status == 200 and live["pos_m"] is not None and live["target_px"] is not None
    status, jpg = _req(client, "GET", "/api/camera.jpg")
    assert status == 200 and jpg[:2] == b"\xff\xd8"
    assert _coils_never_driven(emu)


def test_watchers_cannot_change_anything(rig):
    client, emu, _ = rig
    watcher = _watcher(client)
    before = client.status()
    for method, path, body in [("POST", "/api/connect", {}), ("POST", "/api/disconnect", None),
                               ("POST", "/api/load", {"controller": "pid"}), ("POST", "/api/run/start", {}),
                               ("POST", "/api/run/stop", None), ("POST", "/api/target", {"target_m": [0, -0.07]}),
                               ("POST", "/api/clear_fault", None), ("DELETE", "/api/control", None)]:
        status, data = _req(watcher, method, path, body)
        assert status == 403 and "control" in data["error"], (path, data)
    after = client.status()
    assert after["controller"] == before["controller"] and after["run"] is None
    assert after["target_m"] == before["target_m"]
    assert _coils_never_driven(emu)


def test_one_client_controls_the_other_watches(rig):
    client, _, _ = rig
    other = _watcher(client)
    client.take_control("alice")
    HIT.add(("POST", "/api/control"))
    status, data = other.request("POST", "/api/control", {"client": "bob"})
    assert status == 409 and "alice" in data["error"]
    other.control = "not-the-lease"
    status, data = other.request("POST", "/api/load", {"controller": "pid"})
    assert status == 403 and "alice" in data["error"]
    assert client.status()["control"]["client"] == "alice"
    # renewing with one's own lease works, and giving it back frees it for the other
    assert client.post("/api/control", {"client": "alice"})["control"] == client.control
    status, _ = _req(client, "DELETE", "/api/control")
    assert status == 200 and client.status()["control"] is None
    other.take_control("bob")
    other.call("DELETE", "/api/control")
    client.take_control("alice")


@pytest.mark.parametrize("method,path,body,raw,status,words", [
    ("POST", "/api/load", None, b"{not json", 400, "not JSON"),
    ("POST", "/api/load", None, b"[1, 2]", 400, "JSON object"),
    ("POST", "/api/load", {}, None, 400, "missing 'controller'"),
    ("POST", "/api/load", {"controller": "nope"}, None, 400, "unknown controller"),
    ("POST", "/api/load", {"controller": "missing.onnx"}, None, 400, "not found"),
    ("POST", "/api/load", {"controller": "pentabot3d_ppo"}, None, 400, ""),  # a 3D policy on the 2D rig
    ("POST", "/api/load", {"controller": "pid", "x": 1}, None, 400, "unknown key"),
    ("POST", "/api/run/start", {"hold_m": [0.5, 0.0]}, None, 400, "outside the workspace"),
    ("POST", "/api/run/start", {"hold_m": [0.0]}, None, 400, "2-D"),
    ("POST", "/api/run/start", {"duration_s": -1}, None, 400, "duration_s"),
    ("POST", "/api/run/start", {"duration_s": "long"}, None, 400, "duration_s"),
    ("POST", "/api/run/start", {"targets": {"targets_m": [[0, -0.07]]}, "path": {}}, None, 400, "one of"),
    ("POST", "/api/run/start", {"targets": {"targets_m": [[0, -0.07]], "dwel_s": 1}}, None, 400, "dwel_s"),
    ("POST", "/api/run/start", {"targets": [[0, -0.07]]}, None, 400, "must be an object"),
    ("POST", "/api/run/start", {"path": {"waypoints_m": [[0, "x"]]}}, None, 400, "waypoints_m"),
    ("POST", "/api/run/start", {"speed": 3}, None, 400, "unknown key"),
    ("POST", "/api/target", {}, None, 400, "either"),
    ("POST", "/api/target", {"target_m": [0, -0.07], "pixel": [1, 2]}, None, 400, "either"),
    ("POST", "/api/target", {"target_m": [float("nan"), -0.07]}, None, 400, "non-finite"),
    ("POST", "/api/target", {"target_m": [0.0, 1.0]}, None, 400, "outside"),
    ("POST", "/api/target", {"pixel": ["a", 2]}, None, 400, "pixel"),
    ("POST", "/api/connect", {"port": 7}, None, 400, "port"),
    ("POST", "/api/connect", {"port": "/dev/nonexistent-board"}, None, 409, "cannot connect"),
    ("POST", "/api/run/stop", None, None, 409, "no run"),
    ("GET", "/api/nothing", None, None, 404, "no such endpoint"),
    ("PUT", "/api/status", None, None, 405, "not allowed"),
])
def test_bad_requests_get_4xx_and_change_nothing(rig, method, path, body, raw, status, words):
    client, emu, _ = rig
    client.take_control("alice")
    before = client.status()
    if raw is None and body is not None:
        raw = json.dumps(body).encode()  # NaN passes through as the invalid JSON token NaN
    got, data = client.request(method, path, raw=raw)
    assert got == status, data
    assert isinstance(data, dict) and words in data.get("error", ""), data
    after = client.status()
    for key in ("controller", "run", "target_m", "state"):
        assert after[key] == before[key], key
    assert after["board"]["connected"] and after["board"]["port"] == before["board"]["port"]
    assert _coils_never_driven(emu)


def test_connect_load_clear_and_target_energize_nothing(rig):
    client, emu, _ = rig
    client.take_control("alice")
    assert _req(client, "POST", "/api/connect", {})[0] == 200  # a reconnect
    assert _req(client, "POST", "/api/load", {"controller": "model"})[0] == 200
    assert _req(client, "POST", "/api/clear_fault")[0] == 200
    status, data = _req(client, "POST", "/api/target", {"target_m": [0.0, -0.07]})
    assert status == 200 and data["live"] is False
    assert _req(client, "POST", "/api/disconnect")[0] == 200
    assert client.status()["state"] == "disconnected"
    status, data = client.request("POST", "/api/run/start", {})
    assert status == 409 and "no board" in data["error"]
    assert client.post("/api/connect", {})["connected"]
    time.sleep(0.3)
    assert _coils_never_driven(emu), "no request but a run's start energizes a coil"


def test_run_live_target_and_stop(rig):
    client, emu, _ = rig
    client.take_control("alice")
    status, run = _req(client, "POST", "/api/run/start", {"hold_m": [0.0, -0.075], "duration_s": 60})
    assert status == 200 and run["running"]
    st = client.wait_for(_cycles_over(50), 20, "cycles")
    assert st["state"] == "running"
    for method, path, body in [("POST", "/api/run/start", {}), ("POST", "/api/load", {"controller": "pid"}),
                               ("POST", "/api/connect", {}), ("POST", "/api/clear_fault", None)]:
        got, data = client.request(method, path, body)
        assert got == 409 and "run is in progress" in data["error"], path
    goal = np.array([0.012, -0.065])
    status, data = _req(client, "POST", "/api/target", {"target_m": goal.tolist()})
    assert status == 200 and data["live"]

    def near(s):
        live = client.get("/api/live")
        return live["pos_m"] is not None and np.linalg.norm(np.array(live["pos_m"]) - goal) < 0.002

    client.wait_for(near, 20, "the ball at the new target")
    status, done = _req(client, "POST", "/api/run/stop")
    assert status == 200 and not done["running"] and done["reason"] == "stopped"
    time.sleep(0.2)
    assert _coils_off(emu)
    assert client.status()["state"] == "idle"


def test_estop_from_a_watcher_while_another_controls(rig):
    client, emu, _ = rig
    watcher = _watcher(client)
    client.take_control("alice")
    client.post("/api/run/start", {"hold_m": [0.0, -0.075], "duration_s": 60})
    client.wait_for(_cycles_over(30), 20, "cycles")
    assert np.any(emu.applied_duties()[1]), "the run drives the coils"
    t0 = time.monotonic()
    status, ack = _req(watcher, "POST", "/api/estop")
    assert status == 200 and ack["acknowledged"]
    assert _coils_off(emu), "coils off by the time the e-stop is answered"
    took_s = time.monotonic() - t0
    assert took_s < 1.0
    st = client.wait_for(lambda s: not s["run"]["running"], 5, "the run's end")
    assert st["run"]["reason"] == "emergency_stop" and st["state"] == "fault"
    assert "emergency_stop" in st["board"]["faults"]
    # latched: nothing starts until someone clears it on purpose
    status, data = client.request("POST", "/api/run/start", {})
    assert status == 409 and "emergency_stop" in data["error"]
    time.sleep(0.3)
    assert _coils_off(emu)
    assert client.post("/api/clear_fault")["faults"] == []
    assert client.status()["state"] == "idle" and _coils_off(emu)


def test_runs_log_csv_and_mcap(rig):
    from pentabot.host.telemetry_log import read_log

    client, _, _ = rig
    run = client.status()["run"]
    meta_csv, rows_csv = read_log(run["log_csv"])
    meta_mcap, rows_mcap = read_log(run["log_mcap"])
    assert meta_csv["source"] == "daemon" and meta_mcap["source"] == "daemon"
    cycles = [r for r in rows_csv if not r["event"]]
    assert len(cycles) > 30 and rows_mcap == rows_csv
    assert all(r["t_s"] != "" for r in rows_csv), "a time on every row"
    events = [r["event"] for r in rows_csv if r["event"]]
    assert events[0] == "start" and "emergency_stop" in events and events[-1] == "stop"


def test_websocket_streams(rig):
    from websockets.sync.client import connect

    client, _, _ = rig
    url = client.base_url.replace("http", "ws")
    HIT.update({("WS", "/ws/telemetry"), ("WS", "/ws/camera")})
    with connect(url + "/ws/telemetry", open_timeout=10) as ws:
        kinds = {json.loads(ws.recv(timeout=5))["type"] for _ in range(4)}
    assert kinds == {"status", "live"}
    with connect(url + "/ws/camera", open_timeout=10) as ws:
        frame = ws.recv(timeout=5)
    assert isinstance(frame, bytes) and frame[:2] == b"\xff\xd8"


def test_every_listed_endpoint_was_exercised(rig):
    HIT.add(("POST", "/api/estop"))
    listed = {(m, p) for m, p, _, _ in ENDPOINTS}
    assert listed - HIT == set()


def test_token_is_required_off_loopback_and_estop_stays_open(tmp_path):
    from starlette.testclient import TestClient

    from pentabot.commands.daemon import check_bind
    from pentabot.daemon.api import create_app
    from pentabot.daemon.service import Daemon, DaemonConfig
    from pentabot.daemon.sim_rig import SimRig
    from pentabot.errors import UsageError
    from pentabot.model.controllers.factory import make_controller
    from pentabot.model.scenario import load_scenario

    with pytest.raises(UsageError, match="--token"):
        check_bind("0.0.0.0", None)
    check_bind("0.0.0.0", "s3cret")
    check_bind("127.0.0.1", None)
    daemon = Daemon(SimRig(load_scenario("2d"), (640, 480)), DaemonConfig(log_dir=tmp_path), make_controller)
    try:
        with TestClient(create_app(daemon, token="s3cret")) as http:
            assert http.get("/api/status").status_code == 401
            assert http.get("/api/status?token=wrong").status_code == 401
            assert http.get("/api/status", headers={"Authorization": "Bearer s3cret"}).status_code == 200
            assert http.get("/?token=s3cret").status_code == 200 and http.get("/").status_code == 401
            res = http.post("/api/estop")  # anyone may switch the coils off
            assert res.status_code == 200 and not res.json()["acknowledged"] and "no board" in res.json()["detail"]
    finally:
        daemon.close()
