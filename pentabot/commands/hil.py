"""`pentabot hil`: wall-clock hardware-in-the-loop (the simulated ball in its own process, the
firmware emulator at a real baud rate, an unchanged `pentabot run`), with its timing figures."""

from __future__ import annotations

import argparse

DESCRIPTION = """\
Runs the stack as on a rig, against the wall clock: the firmware emulator behind a pty at a real
baud rate; the simulated ball in its own process, driven by the duties the emulated board
applies, filmed by a simulated camera at its frame rate and latency that publishes its frames in
shared memory; and `pentabot run --camera shm:FRAMES`, unchanged, as the host. Nothing waits for
anything: a late host misses its deadline, as on a rig.

Reports: deadline misses (periods without a command), command-interval jitter, cycle work,
exposure -> PWM latency (frame exposure to the board applying the duty computed from it),
link round trip, and whether the ball was held. Files in --out: telemetry.csv (the host's log),
world.npz (exposures, truth), board_duties.csv (every applied change), run.log, report.json.

examples:
  pentabot hil --duration-s 60                                    # 10 ms, 100 fps camera
  pentabot hil --period-ms 1 --fps 1000 --camera-size 320x240 --baud 1000000 --duration-s 60
  pentabot hil --duration-s 60 --realtime --busy 2                # SCHED_FIFO, a busy machine
  pentabot hil --board simavr --duration-s 60                     # the real AVR image in simavr
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    from pentabot import cli_args as ca

    p.description = DESCRIPTION
    p.add_argument("--scenario", default="2d", type=ca.SCENARIO, help="2d or 3d (default 2d)")
    p.add_argument("--period-ms", type=ca.number(0.5, 100, unit="ms"), default=None,
                   help="control period, ms (default: the scenario's)")
    p.add_argument("--fps", type=ca.number(1, 10000, unit="fps"), default=None,
                   help="camera frame rate (default: one frame per period)")
    p.add_argument("--latency-ms", type=ca.number(0, 1000, unit="ms"), default=None,
                   help="camera latency, exposure to delivery (default: the scenario's latency in frames)")
    p.add_argument("--camera-size", default="640x480", type=ca.CAMERA_SIZE, help="frame size WxH (default 640x480)")
    p.add_argument("--duration-s", type=ca.number(0, 3600, lo_open=True, unit="s"), default=10.0,
                   help="length of the run (default 10 s)")
    p.add_argument("--baud", type=ca.PACED_BAUD, default=1_000_000,
                   help="emulated serial baud rate (default 1000000; 0 = unpaced)")
    p.add_argument("--controller", default=None, type=ca.CONTROLLER,
                   help="pid, model or POLICY.onnx (default: the shipped policy at its own period, else model)")
    p.add_argument("--realtime", action="store_true", help="run the host with --realtime and the world real-time too")
    p.add_argument("--busy", type=ca.integer(0, 64), default=0,
                   help="CPU-bound load processes beside the loop (default 0)")
    p.add_argument("--out", default="out/hil", type=ca.output_dir("output folder"),
                   help="folder for the logs and report.json (default out/hil)")
    p.add_argument("--board", choices=("emulator", "simavr"), default="emulator",
                   help="the board behind the pty: the firmware emulator (default), or the real AVR image "
                        "in simavr paced to the wall clock (built for --baud)")
    p.add_argument("--seed", type=ca.SEED, default=0, help="seed of the world and camera noise")
    p.add_argument("--spin-us", type=ca.SPIN_US, default=0.0, metavar="N",
                   help="the host's `run --spin-us`: " + ca.SPIN_HELP)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pentabot.host.camera import parse_size
    from pentabot.sil.hil import HilSettings, run_hil

    settings = HilSettings(scenario=args.scenario, period_ms=args.period_ms, fps=args.fps, latency_ms=args.latency_ms,
                           size=parse_size(args.camera_size), duration_s=args.duration_s, baud=args.baud,
                           controller=args.controller, realtime=args.realtime, busy=args.busy, out=Path(args.out),
                           seed=args.seed, board=args.board, spin_us=args.spin_us)
    report = run_hil(settings)
    for line in report.lines():
        print(line)
    print(f"report: {Path(args.out) / 'report.json'}")
    return 0 if report.held else 1
