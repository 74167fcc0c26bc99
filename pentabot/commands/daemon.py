"""`pentabot daemon`: the long-running host service: owns the board and the camera, keeps the
coils off until a run is started through its local API, and serves the dashboard."""

from __future__ import annotations

import argparse

from pentabot import cli_args as ca

DESCRIPTION = """\
A service for a rig left powered for hours: it owns the board and the camera, keeps every
coil off until a client starts a run, and serves a local API (HTTP + WebSocket) and a web
dashboard (open http://127.0.0.1:8765/): live camera with the ball, target and workspace,
click to set a target, plots, firmware counters and faults, connect/load/start/stop, and a
big emergency-stop button. One client controls at a time (POST /api/control); the others
watch. The emergency stop is honoured from anyone, first in line.

It binds 127.0.0.1 unless told otherwise, and binding anything else needs --token (or the
PENTABOT_DAEMON_TOKEN environment variable). If the daemon dies, the board's watchdog turns
the coils off; when it starts again it comes up idle. Every run writes a CSV and an MCAP
log under --log-dir.

examples:
  pentabot daemon --port /dev/ttyACM0 --camera 0 --calibration calib.json --policy pentabot2d_ppo
  pentabot emulate --link /tmp/pentabot-board &        # fully in software:
  pentabot daemon --port /tmp/pentabot-board --camera sim
  curl -s localhost:8765/api                           # the endpoints
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description = DESCRIPTION
    p.add_argument("--port", default=None, type=ca.SERIAL_PORT,
                   help="the board's serial port (or an emulator's pty); without it, connect later (POST /api/connect)")
    p.add_argument("--baud", type=ca.BAUD, default=115200, help="serial baud rate (default 115200)")
    p.add_argument("--camera", default="0", type=ca.text("--camera", 1000),
                   help="camera: a device index, a video file, a URL, or 'sim'")
    p.add_argument("--camera-size", default="640x480", type=ca.CAMERA_SIZE,
                   help="frame size WxH the calibration was made at")
    p.add_argument("--calibration", type=ca.input_file("calibration file", text=True),
                   help="calibration file from `pentabot calibrate` (not needed with --camera sim)")
    who = p.add_mutually_exclusive_group()
    who.add_argument("--policy", type=ca.POLICY,
                     help="policy loaded at start (.onnx or a shipped name); change it with POST /api/load")
    who.add_argument("--controller", choices=("pid", "model"), help="a classical baseline instead (default model)")
    p.add_argument("--scenario", default="2d", type=ca.SCENARIO,
                   help="2d, 3d, transport or a scenario .toml (default 2d)")
    p.add_argument("--host", default="127.0.0.1", type=ca.text("--host", 255, pattern=r"[0-9A-Za-z.:\-]+"),
                   help="address to bind (default 127.0.0.1; others need --token)")
    p.add_argument("--http-port", type=ca.integer(1, 65535), default=8765,
                   help="TCP port of the API and dashboard (default 8765)")
    p.add_argument("--token", default=None, type=ca.text("--token", 256, pattern=r"[!-~]{8,}"),
                   help="API token, 8+ printable characters (default: $PENTABOT_DAEMON_TOKEN); required off loopback")
    p.add_argument("--log-dir", default="out/daemon", type=ca.output_dir("--log-dir"),
                   help="a folder per run: CSV + MCAP (default out/daemon)")
    p.add_argument("--log-frames-hz", type=ca.number(0, 30, unit="Hz"), default=2.0,
                   help="camera frames per second into the MCAP log (0: none; default 2)")
    p.add_argument("--lost-frames", type=ca.integer(1, 10000), default=10,
                   help="frames without a ball before a safe stop (default 10)")
    p.add_argument("--reconnect-s", type=ca.number(0, 600, unit="s"), default=2.0,
                   help="time a lost link may take to come back (default 2)")
    p.add_argument("--lease-s", type=ca.number(1, 3600, unit="s"), default=15.0,
                   help="a controlling client's lease, renewed by each of its requests (default 15 s)")
    p.add_argument("--seed", type=ca.SEED, default=0, help="seed of the simulated ball and camera (--camera sim)")
    p.add_argument("--sim-fast", action="store_true",
                   help="--camera sim only: step the simulated world as fast as the machine allows (soak tests)")


def check_bind(host: str, token: str | None) -> None:
    """Binding anything but loopback needs a token (a UsageError saying so otherwise)."""
    from pentabot.errors import UsageError

    if host not in ("127.0.0.1", "localhost", "::1") and not token:
        raise UsageError(f"--host {host} exposes the rig beyond this machine: give --token (or set "
                         "PENTABOT_DAEMON_TOKEN), or bind 127.0.0.1")


def build_daemon(args: argparse.Namespace):
    """The Daemon for these options (rig opened and checked, nothing energized)."""
    from pathlib import Path

    from pentabot.daemon.service import Daemon, DaemonConfig
    from pentabot.errors import UsageError
    from pentabot.host.camera import parse_size
    from pentabot.model.controllers.factory import make_controller
    from pentabot.model.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    spec = args.policy or args.controller or "model"
    make_controller(spec, scenario)  # checked before the camera and the board are touched
    size = parse_size(args.camera_size)
    if args.camera == "sim":
        from pentabot.daemon.sim_rig import SimRig

        rig = SimRig(scenario, size, seed=args.seed, realtime=not args.sim_fast)
    else:
        if args.sim_fast:
            raise UsageError("--sim-fast is for --camera sim only (a real rig runs in real time)")
        if not args.calibration:
            raise UsageError("--calibration FILE is needed with a real camera: make one with `pentabot calibrate`")
        from pentabot.daemon.rig import CameraRig
        from pentabot.host.calibration import load_calibration

        rig = CameraRig(scenario, load_calibration(args.calibration), args.camera, size)
    config = DaemonConfig(port=args.port, baud=args.baud, controller=spec,
                          log_dir=Path(args.log_dir), lost_frames=args.lost_frames, reconnect_s=args.reconnect_s,
                          lease_s=args.lease_s, log_frames_hz=args.log_frames_hz)
    try:
        return Daemon(rig, config, make_controller)
    except Exception:
        rig.close()
        raise


def run(args: argparse.Namespace) -> int:
    import logging
    import os

    from pentabot.extras import DAEMON_MODULES, require

    require("daemon", DAEMON_MODULES, "pentabot daemon")
    import uvicorn

    from pentabot.daemon.api import create_app
    from pentabot.daemon.service import RequestError, running_daemon
    from pentabot.errors import UsageError

    token = args.token or os.environ.get("PENTABOT_DAEMON_TOKEN") or None
    if token is not None and not (len(token) >= 8 and all(33 <= ord(c) <= 126 for c in token)):
        raise UsageError("the API token must be 8 or more printable characters without spaces")
    check_bind(args.host, token)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        daemon = build_daemon(args)
    except RequestError as exc:
        raise UsageError(str(exc)) from None
    with running_daemon(daemon):
        state = daemon.status()
        board = state["board"]
        print(f"pentabot daemon: http://{args.host}:{args.http_port}/  state {state['state']}, "
              f"board {'connected' if board['connected'] else 'not connected'} "
              f"({board.get('error') or board.get('port') or 'no --port'}), camera {args.camera}, "
              f"controller {state['controller']['name']}; coils off", flush=True)
        config = uvicorn.Config(create_app(daemon, token), host=args.host, port=args.http_port,
                                log_level="warning", ws="websockets-sansio", lifespan="off")
        uvicorn.Server(config).run()
    print("pentabot daemon: stopped; coils off", flush=True)
    return 0
