"""`pentabot identify`: a rig's parameters from a telemetry log, as a scenario file."""

from __future__ import annotations

import argparse

from pentabot import cli_args as ca

DESCRIPTION = """\
Fits what the log reveals about the rig that made it: each coil's field gain (k_scale) and
time constant L/R, the ball's net weight, the drag, the camera's latency (whole frames) and
noise. Prints each estimate with its 1-sigma uncertainty, writes a residual figure and a
scenario file that every command accepts (--scenario rig.toml).

Record the log with an excitation run first (a conservative, latency-predicting hold plus a
small PRBS on the duties):
  pentabot run --port /dev/ttyACM0 --camera 0 --calibration calib.json --excite --duration-s 60
A plain run's log works too, with wider uncertainty. Logs that are too short or do not
excite the coils are refused with the reason.

The motion cannot separate the ball's mass from the field gain, nor R from k (they act as
ratios): weigh the ball and measure R with an ohmmeter and pass them (--ball-mass-kg,
--coil-r-ohm), or the nominal values stand in (the file still moves the ball the same way).

examples:
  pentabot demo --excite --duration-s 40 --out out/excite        # a log made fully in software
  pentabot identify out/excite/telemetry.csv --scenario 2d --out rig.toml
  pentabot bench control --scenario rig.toml --controller model  # check with the model-based controller
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description = DESCRIPTION
    p.add_argument("log", nargs="?", type=ca.input_file("telemetry log", text=True),
                   help="telemetry log (CSV) of a run on the rig")
    p.add_argument("--scenario", default="2d", type=ca.SCENARIO,
                   help="the nominal scenario the run used (2d, 3d, transport or a .toml)")
    p.add_argument("--out", default="rig.toml", type=ca.output_file("scenario file", suffixes=(".toml",)),
                   help="scenario file to write (default rig.toml)")
    p.add_argument("--plot", default=None, type=ca.output_file("residual figure", suffixes=(".png",)),
                   help="residual figure (default: next to --out, *_residuals.png)")
    p.add_argument("--ball-mass-kg", type=ca.number(1e-6, 1.0, unit="kg"), default=None,
                   help="the ball's weighed mass, kg (default nominal)")
    p.add_argument("--coil-r-ohm", type=ca.number(0.1, 1e4, unit="ohm"), nargs="+", default=None,
                   help="measured coil resistance(s), ohm: one for all or one per coil (default nominal)")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from tqdm import tqdm

    from pentabot.errors import UsageError
    from pentabot.ident.identify import identify_log, report, write_outputs
    from pentabot.model.scenario import load_scenario

    if not args.log:
        raise UsageError("give the telemetry log to identify: pentabot identify LOG --scenario S --out rig.toml")
    if args.ball_mass_kg is not None and not 1e-6 <= args.ball_mass_kg <= 1.0:
        raise UsageError(f"--ball-mass-kg must be within [1e-6, 1] kg, got {args.ball_mass_kg}")
    if args.coil_r_ohm is not None and not all(0.1 <= r <= 1e4 for r in args.coil_r_ohm):
        raise UsageError(f"--coil-r-ohm values must be within [0.1, 1e4] ohm, got {args.coil_r_ohm}")
    nominal = load_scenario(args.scenario)
    bar = tqdm(total=5, desc="latency candidates", leave=False)
    ident = identify_log(args.log, nominal, args.ball_mass_kg,
                         None if args.coil_r_ohm is None else (args.coil_r_ohm if len(args.coil_r_ohm) > 1
                                                                else args.coil_r_ohm[0]),
                         progress=lambda _: bar.update(1))
    bar.close()
    out = Path(args.out)
    plot = Path(args.plot) if args.plot else out.with_name(out.stem + "_residuals.png")
    scn_path, fig = write_outputs(ident, nominal, out, args.log, plot)
    print(report(ident, nominal))
    load_scenario(scn_path)  # what every command will do with it: fail here, not there
    print(f"wrote {scn_path}, {fig}")
    return 0
