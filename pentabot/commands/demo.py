"""`pentabot demo`: the whole stack closed in software (simulator, camera, vision, controller,
protocol, firmware emulator or simavr); prints the bench metrics and writes a figure and a log."""

from __future__ import annotations

import argparse

from pentabot import cli_args as ca

DESCRIPTION = """\
Runs the paper's Fig. 2 loop with the rig replaced by the simulator: the simulated ball is
rendered into camera frames, the host's vision finds it, the controller (the shipped policy
for the scenario, or the model-based baseline until one ships) decides the duties, which go
through the real protocol to the firmware's portable core on a pseudo-terminal (or to the real
AVR image in simavr), and the duties the firmware applied drive the simulated coils.

examples:
  pentabot demo                                   # 2D, default controller, emulator
  pentabot demo --scenario 3d --controller pid
  pentabot demo --firmware simavr --switches 3    # the real AVR firmware in simavr
  pentabot demo --period-ms 1                     # a 10x faster loop than the paper's
  pentabot demo --excite --duration-s 40 --out out/excite   # an identification log, fully in software
                                                  # (then: pentabot identify out/excite/telemetry.csv)
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    from pentabot.sil.demo import FAULTS

    p.description = DESCRIPTION
    p.add_argument("--scenario", default="2d", type=ca.SCENARIO,
                   help="2d, 3d, transport or a scenario .toml (default 2d)")
    p.add_argument("--controller", default=None, type=ca.CONTROLLER,
                   help="pid, model or a policy .onnx (default: the shipped policy of the scenario, else model)")
    p.add_argument("--firmware", choices=("emulator", "simavr"), default="emulator",
                   help="the board: the firmware core in the emulator, or the AVR image in simavr (default emulator)")
    p.add_argument("--switches", type=ca.integer(1, 10000), default=6, help="number of target switches (default 6)")
    p.add_argument("--dwell-s", type=ca.number(0.05, 3600, unit="s"), default=3.0,
                   help="time at each target, s (default 3)")
    p.add_argument("--period-ms", type=ca.number(0.5, 100, unit="ms"), default=None,
                   help="control period, ms (default: the scenario's, 10)")
    p.add_argument("--seed", type=ca.SEED, default=0, help="seed of targets, physics and camera noise (default 0)")
    p.add_argument("--baud", type=ca.PACED_BAUD, default=0, help="emulator byte pacing, baud (default 0: unpaced)")
    p.add_argument("--inject", default=None, metavar="FAULT", choices=tuple(FAULTS),
                   help="inject a fault to watch the safe stop: ball-lost, fall, nan, stall, unplug, sigterm")
    p.add_argument("--inject-at-s", type=ca.number(0, 3600, unit="s"), default=1.0,
                   help="when the fault is injected, s (default 1)")
    p.add_argument("--out", default="out/demo", type=ca.output_dir("output folder"),
                   help="folder for the figure, CSV and telemetry log (default out/demo)")
    p.add_argument("--duration-s", type=ca.number(1.0, ca.MAX_RUN_S, unit="s"), default=None,
                   help="with --excite: length of the run, s (one target held; default 40)")
    p.add_argument("--rig", default=None, type=ca.SCENARIO,
                   help="a scenario .toml the simulated rig is made of, when it differs from --scenario "
                        "(the controller knows only --scenario): e.g. a rig to identify")
    from pentabot.commands.run import add_excite_arguments

    add_excite_arguments(p)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    import numpy as np

    from pentabot.extras import MissingExtraError
    from pentabot.host.safety import exit_code
    from pentabot.sil.demo import run_demo
    from pentabot.host.session import latency_table
    from pentabot.model.results import report
    from pentabot.model.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    out = Path(args.out)  # made by the telemetry log, once the inputs are known to be good
    period_s = args.period_ms * 1e-3 if args.period_ms is not None else None
    from pentabot.commands.run import exciting_controller

    controller = exciting_controller(args, scenario) or args.controller
    switches, dwell_s = args.switches, args.dwell_s
    if args.excite:
        switches, dwell_s = 1, args.duration_s or 40.0
    rig = load_scenario(args.rig) if args.rig else None
    res = run_demo(scenario, controller, args.firmware, seed=args.seed, switches=switches,
                   dwell_s=dwell_s, period_s=period_s, log_path=out / "telemetry.csv", baud=args.baud,
                   inject=args.inject, inject_at_s=args.inject_at_s, rig=rig)
    out.mkdir(parents=True, exist_ok=True)
    print(f"demo: scenario {scenario.name}, controller {res.controller}, firmware {res.firmware}")
    print(f"stop: {res.loop.reason.value}: {res.loop.message} after {res.loop.cycles} cycles")
    if res.final_applied is None:
        print("coils after the run: unknown (the firmware could not be asked)")
    else:
        state = "off" if not np.any(res.final_applied) else f"ON {np.round(res.final_applied, 3).tolist()}"
        how = ("the emulator process exited: nothing drives them" if args.inject == "unplug"
               else "as the firmware applied them")
        print(f"coils after the run: {state} ({how})")
    print(report(res.bench))
    print("latency per cycle (host side):")
    print(latency_table(res.loop))
    written = [res.bench.to_csv(out / "demo_trajectory.csv"), res.log_path]
    try:
        written.insert(0, res.bench.plot(out / "demo.png"))
    except MissingExtraError as exc:  # the run and its figures above stand without the picture
        print(f"no figure: {exc}")
    print(f"wrote {', '.join(str(p) for p in written)}")
    return exit_code(res.loop)
