"""`pentabot run`: the control loop on a rig: camera -> vision -> controller -> board, with a
crash-safe telemetry log and a safe stop (coils off) on any fault."""

from __future__ import annotations

import argparse

from pentabot import cli_args as ca

# below this control period `--mcap auto` writes no live MCAP twin: at ~0.1-0.6 ms of CPU a row
# (six JSON messages) it would take a large share of a 1 ms loop's CPU
MCAP_LIVE_MIN_PERIOD_S = 0.005

DESCRIPTION = """\
Drives a rig: every control period a camera frame is read, the ball is found and its state
estimated, the controller (an exported policy, or a classical baseline) decides the duties,
and they go to the board. Everything is checked before a coil is energized: the camera gives
frames of the right size, the calibration file matches the scenario, the policy is for this
scenario and observation layout, the firmware speaks this protocol version.

Safe stop, coils off, then a message, on: ball lost for --lost-frames frames, ball outside the
workspace, a non-finite action, a serial error not recovered within --reconnect-s, a firmware
fault, SIGINT or SIGTERM. Every cycle is logged (CSV, readable after kill -9).

examples:
  pentabot calibrate --camera 0 --scenario 2d --out calib.json
  pentabot run --port /dev/ttyACM0 --camera 0 --calibration calib.json \\
               --policy pentabot/policies/pentabot2d_ppo.onnx --targets targets.toml
  pentabot emulate &    # then, against the emulator with the simulated camera and ball:
  pentabot run --port /dev/pts/7 --camera sim --controller model --duration-s 5

system identification (then `pentabot identify LOG --scenario S --out rig.toml`):
  pentabot run --port /dev/ttyACM0 --camera 0 --calibration calib.json --excite --duration-s 60
  --excite holds the ball at the workspace centre (or --targets) with a latency-predicting
  model-based (or --controller pid) hold and adds a PRBS (or chirp) of --excite-amplitude duty
  to every coil (--excite-latency-frames: the latency the hold predicts over, if you know it);
  the excitation pauses while the ball is off target by more than half the workspace.
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description = DESCRIPTION
    p.add_argument("--port", required=True, type=ca.SERIAL_PORT,
                   help="serial port of the board, auto (a Mega found by its USB id), or an emulator's /dev/pts/N")
    p.add_argument("--baud", type=ca.BAUD, default=115200, help="serial baud rate (default 115200)")
    p.add_argument("--camera", default="0", type=ca.text("--camera", 1000),
                   help="camera: a device index, a video file, a URL, shm:PATH (frames published in shared memory, "
                        "e.g. by `pentabot hil`), or 'sim' (simulated ball and camera in lock step)")
    p.add_argument("--camera-size", default="640x480", type=ca.CAMERA_SIZE,
                   help="frame size WxH the calibration was made at")
    p.add_argument("--calibration", type=ca.input_file("calibration file", text=True),
                   help="calibration file from `pentabot calibrate` (not needed with --camera sim)")
    who = p.add_mutually_exclusive_group()
    who.add_argument("--policy", type=ca.POLICY, help="exported policy (.onnx)")
    who.add_argument("--controller", choices=("pid", "model"), help="a classical baseline instead of a policy")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--targets", type=ca.input_file("targets file", text=True),
                       help="TOML/YAML: targets_m = [[x, y], ...], dwell_s = 3")
    where.add_argument("--path", type=ca.input_file("path file", text=True),
                       help="TOML/YAML: waypoints_m = [[x, y], ...], leg_s = 3, laps = 1")
    p.add_argument("--scenario", default="2d", type=ca.SCENARIO,
                   help="2d, 3d, transport or a scenario .toml (default 2d)")
    p.add_argument("--period-ms", type=ca.number(0.5, 100, unit="ms"), default=None,
                   help="control period, ms (default: the scenario's)")
    p.add_argument("--duration-s", type=ca.number(0, ca.MAX_RUN_S, lo_open=True, unit="s"), default=None,
                   help="stop after this long (default: the targets' or path's length, else 30 s)")
    p.add_argument("--lost-frames", type=ca.integer(1, 10000), default=10,
                   help="frames without a ball before a safe stop (default 10)")
    p.add_argument("--reconnect-s", type=ca.number(0, 600, unit="s"), default=2.0,
                   help="time a lost link may take to come back (default 2)")
    p.add_argument("--log", default="out/run/telemetry.csv", type=ca.output_file("log file"),
                   help="telemetry log (CSV) path")
    p.add_argument("--mcap", choices=("auto", "on", "off"), default="auto",
                   help="its MCAP twin beside it, written live: on, off, or auto (default): on at control periods of "
                        f"{MCAP_LIVE_MIN_PERIOD_S * 1e3:g} ms and more; a faster loop cannot spare its CPU (make it "
                        "afterwards with `pentabot log convert LOG.csv`)")
    p.add_argument("--seed", type=ca.SEED, default=0, help="seed of the simulated camera/ball (--camera sim)")
    p.add_argument("--realtime", action="store_true",
                   help="ask for SCHED_FIFO, one CPU and locked memory (where permitted); print what was granted")
    p.add_argument("--rt-priority", type=ca.integer(1, 99), default=50,
                   help="SCHED_FIFO priority with --realtime (1..99, default 50)")
    p.add_argument("--cpu", type=ca.integer(0, 4095), default=None,
                   help="CPU to pin to with --realtime (default: an isolated CPU, else the last one)")
    p.add_argument("--spin-us", type=ca.SPIN_US, default=0.0, metavar="N", help=ca.SPIN_HELP)
    add_excite_arguments(p)


def add_excite_arguments(p: argparse.ArgumentParser) -> None:
    """The excitation options (shared with `pentabot demo`)."""
    g = p.add_argument_group("excitation for system identification")
    g.add_argument("--excite", action="store_true",
                   help="hold the ball with a careful baseline, add a PRBS/chirp to the duties (log for `identify`)")
    g.add_argument("--excite-kind", choices=("prbs", "chirp"), default="prbs", help="excitation signal (default prbs)")
    g.add_argument("--excite-amplitude", type=ca.number(0.0, 0.3, lo_open=True, unit="duty"),
                   default=None,
                   help="excitation amplitude, duty (default: 55 %% of the duty that holds the ball at the "
                        "workspace centre, at most 0.2: 0.2 in 2D, 0.077 in 3D)")
    g.add_argument("--excite-seed", type=ca.SEED, default=0, help="seed of the PRBS (default 0)")
    g.add_argument("--excite-latency-frames", type=ca.integer(0, 10, unit="frames"), default=None, metavar="N",
                   help="camera latency the hold predicts over (default: the scenario camera's plus one, the "
                        "middle of 0-3 frames for a nominal 1; set it when you know the rig's, e.g. from `identify`)")


def exciting_controller(args: argparse.Namespace, scenario):
    """The excitation run's controller from the options (None without --excite)."""
    if not getattr(args, "excite", False):
        return None
    from pentabot.errors import UsageError
    from pentabot.ident.excite import ExcitationSpec, ExcitingController, hold_controller

    kind = getattr(args, "controller", None) or "model"
    if getattr(args, "policy", None) or kind not in ("model", "pid"):
        raise UsageError("--excite holds the ball with a classical baseline: use --controller model or pid, "
                         "not a policy")
    spec = ExcitationSpec(kind=args.excite_kind, amplitude=args.excite_amplitude, seed=args.excite_seed,
                          hold_latency_frames=getattr(args, "excite_latency_frames", None))
    return ExcitingController(hold_controller(scenario, kind), scenario, spec)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from pentabot.errors import UsageError
    from pentabot.host.calibration import calibrate_with_balls, load_calibration
    from pentabot.host.camera import parse_size
    from pentabot.sil.sim_camera import SimCamera, open_camera
    from pentabot.host.control_loop import LOCKSTEP_WATCHDOG_MS, ControlLoop, LoopConfig
    from pentabot.host.safety import exit_code
    from pentabot.host.estimator import VisionPipeline
    from pentabot.host.link import BoardLink
    from pentabot.host.port_discovery import resolve_port
    from pentabot.host.realtime import CpuMeter, request_realtime
    from pentabot.host.session import latency_table, open_log, telemetry_fields
    from pentabot.sil.sim_world import SimWorld, reported_duties
    from pentabot.host.targets_file import load_path, load_targets
    from pentabot.model.controllers.factory import make_controller
    from pentabot.model.observation import ObservationBuilder
    from pentabot.model.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    if args.period_ms:
        scenario = scenario.with_overrides(control_period_s=args.period_ms * 1e-3)
    controller = exciting_controller(args, scenario) or make_controller(args.policy or args.controller or "model",
                                                                        scenario)
    if args.targets:
        target_at, length_s = load_targets(args.targets, scenario)
    elif args.path:
        target_at, length_s = load_path(args.path, scenario)
    else:
        center = np.asarray(scenario.workspace_center_m, float)
        target_at, length_s = (lambda t: center), (60.0 if args.excite else 30.0)
    duration = args.duration_s or length_s
    size = parse_size(args.camera_size)
    sim = args.camera == "sim"
    if sim and args.calibration:
        raise UsageError("--calibration is not used with --camera sim (the simulated camera is calibrated "
                         "on the spot): drop it, or use a real camera")
    port = resolve_port(args.port)
    budget_share = None
    if args.realtime:
        # before the link's reader thread and the camera's grabber start: they inherit it
        rt = request_realtime(args.rt_priority, args.cpu)
        for line in rt.lines():
            print(line)
        budget_share = rt.cpu_budget_share()
    if sim:
        calibration = calibrate_with_balls(SimCamera(scenario, seed=args.seed + 1, size=size), scenario)
    elif not args.calibration:
        raise UsageError("--calibration FILE is needed with a real camera: make one with `pentabot calibrate`")
    else:
        calibration = load_calibration(args.calibration)
    camera = vision = None
    if not sim:
        # The camera, its frame size and the calibration are checked before the board is touched.
        camera = open_camera(args.camera, scenario, size=size)
        camera.open()
        vision = VisionPipeline(camera, calibration, scenario, controller=controller)
        vision.measure()
    try:
        with BoardLink(port, baud=args.baud, reconnect_timeout_s=args.reconnect_s) as link:
            link.prepare_to_drive()  # a latched fault other than a stale watchdog trip stops us here
            world = None
            if sim:
                # lock step runs slower than real time on a busy machine: the demo's watchdog
                link.configure(watchdog_timeout_ms=LOCKSTEP_WATCHDOG_MS)
                world = SimWorld(scenario, reported_duties(link), seed=args.seed)
                camera = SimCamera.for_scenario(scenario, seed=args.seed, size=size, state_fn=world.camera_state)
                camera.open()
                vision = VisionPipeline(camera, calibration, scenario, controller=controller)
            mcap = args.mcap == "on" or (args.mcap == "auto" and scenario.control_period_s >= MCAP_LIVE_MIN_PERIOD_S)
            if not mcap and args.mcap == "auto":
                print(f"log: no live MCAP twin at a {scenario.control_period_s * 1e3:g} ms period (it costs ~0.1-0.6 "
                      f"ms of CPU a row); make it afterwards with `pentabot log convert {args.log}`, or pass --mcap on")
            log = open_log(args.log, scenario, controller, ObservationBuilder(scenario).obs_dim, mcap=mcap,
                           port=port, camera=args.camera, firmware=str(link.identity),
                           excitation=getattr(controller, "spec").as_dict() if args.excite else None)  # noqa: B009 (the excite wrapper's)
            config = LoopConfig(period_s=scenario.control_period_s, duration_s=duration,
                                lost_frames_limit=args.lost_frames, realtime=not sim, lockstep=sim,
                                reconnect_timeout_s=args.reconnect_s, spin_s=0.0 if sim else args.spin_us * 1e-6,
                                cpu_budget_share=budget_share,
                                # the simulated rig starts held (bumpless); a real one is not known to be
                                handover_duty=world.hold_duty if world is not None else None)

            assert vision is not None  # made above for either kind of camera
            if args.realtime:
                from pentabot.host.log_writer import BackgroundLog

                log = BackgroundLog(log)   # rows written off the control thread (pentabot.host.log_writer)
            with log:
                loop = ControlLoop(scenario, vision, controller, link, target_at, config, log=log, world=world,
                                   telemetry_fields=telemetry_fields())
                with CpuMeter() as cpu:
                    result = loop.run()
                stats = link.link_stats()
    finally:
        if camera is not None:
            camera.close()
    print(latency_table(result))
    if args.realtime:
        print(cpu.line())
        if budget_share is not None:
            print(f"realtime: cpu budget {100 * budget_share:.1f} % of a CPU: {result.budget_sleeps} sleeps after a "
                  f"cycle, {result.budget_sleep_s * 1e3:.1f} ms in all, kept the kernel's real-time cap from stopping "
                  "the host")
    for line in stats.lines():
        print(f"link: {line}")
    print(f"{result.reason.value}: {result.message} after {result.cycles} cycles; coils off; log {log.path}")
    return exit_code(result)
