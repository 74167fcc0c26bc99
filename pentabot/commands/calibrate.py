"""`pentabot calibrate`: fit the camera's pixel-to-workspace mapping and save it to a file."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np

from pentabot import cli_args as ca


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--camera", default="sim", type=ca.text("--camera", 1000),
                   help="'sim' (the simulated camera), a device index (0), a video file or a URL (default sim)")
    p.add_argument("--scenario", default="2d", type=ca.SCENARIO,
                   help="2d, 3d, transport or a scenario .toml (default 2d)")
    p.add_argument("--out", default="calib.json", type=ca.output_file("output file"),
                   help="calibration file to write (JSON; default calib.json)")
    p.add_argument("--method", choices=("balls", "marker", "points"), default=None,
                   help="balls: render the ball at known grid positions (sim only); marker: a printed circle grid "
                        "in the plane of motion (2D); points: hand-measured pixel/world pairs from --points "
                        "(default: balls for sim, marker otherwise)")
    p.add_argument("--points", type=ca.input_file("--points file", text=True),
                   help="JSON file of {\"points\": [{\"view\": 0, \"pixel\": [u, v], \"world_m\": [...]}]}")
    p.add_argument("--marker-rows", type=ca.integer(2, 50), default=5, help="circle grid rows (default 5)")
    p.add_argument("--marker-cols", type=ca.integer(2, 50), default=7, help="circle grid columns (default 7)")
    p.add_argument("--marker-spacing-mm", type=ca.number(0.5, 200, unit="mm"), default=8.0,
                   help="centre-to-centre dot spacing, mm (default 8)")
    p.add_argument("--marker-frames", type=ca.integer(1, 100000), default=60,
                   help="frames to try before giving up on the marker")
    p.add_argument("--camera-size", default="640x480", type=ca.CAMERA_SIZE, help="frame size WxH (default 640x480)")
    p.add_argument("--grid", type=ca.integer(2, 50), default=5, help="balls method: positions per axis (default 5)")
    p.add_argument("--check", type=ca.integer(0, 100000), default=200,
                   help="sim camera: verify on this many random positions and print the error (0: skip)")
    p.add_argument("--noise", type=ca.number(0, 100, unit="gray levels"), default=3.0,
                   help="sim camera: sensor noise, gray levels (default 3)")
    p.add_argument("--blur", type=ca.number(0, 20, unit="px"), default=0.8,
                   help="sim camera: defocus blur sigma, px (default 0.8)")
    p.add_argument("--lighting", type=ca.number(0.05, 20), default=1.0, help="sim camera: brightness gain (default 1)")
    p.add_argument("--seed", type=ca.SEED, default=0, help="sim camera noise seed")


def _marker_image(camera: Any, args: argparse.Namespace, scenario: Any) -> np.ndarray:
    """A frame showing the marker: rendered by the simulated camera, else the first live frame it is found in."""
    from pentabot.host.calibration import find_marker, marker_points
    from pentabot.sil.sim_camera import SimCamera

    if isinstance(camera, SimCamera):
        pts = marker_points(scenario, args.marker_rows, args.marker_cols, args.marker_spacing_mm * 1e-3)
        return camera.render_marker(pts, 0.2 * args.marker_spacing_mm * 1e-3)
    last = camera.read().image
    for _ in range(max(1, args.marker_frames) - 1):
        if find_marker(last, args.marker_rows, args.marker_cols) is not None:
            break
        last = camera.read().image
    return last  # the last frame tried: calibrate_with_marker says the marker was not found


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from pentabot.errors import UsageError
    from pentabot.host.calibration import (calibrate_with_balls, calibrate_with_marker, fit_calibration,
                                           load_points, save_calibration)
    from pentabot.host.camera import parse_size
    from pentabot.sil.sim_camera import open_camera
    from pentabot.model.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    size = parse_size(args.camera_size)
    is_sim = args.camera == "sim"
    method = args.method or ("balls" if is_sim else "marker")
    if method == "balls" and not is_sim:
        raise UsageError("--method balls needs --camera sim (it places the ball itself); "
                         "on a rig use --method marker (2D) or --method points")
    if args.points and method != "points":
        raise UsageError(f"--points is only read with --method points (this is --method {method})")
    if method == "points" and not args.points:
        raise UsageError("--method points needs --points FILE with measured pixel/world pairs")
    if args.marker_rows < 2 or args.marker_cols < 2 or args.marker_rows == args.marker_cols:
        raise UsageError("--marker-rows and --marker-cols must be >= 2 and differ (so the grid has an orientation)")
    kw = dict(noise=args.noise, blur=args.blur, lighting=args.lighting) if is_sim else {}
    camera = open_camera(args.camera, scenario, size=size, seed=args.seed, **kw)
    camera.open()
    try:
        if method == "balls":
            cal = calibrate_with_balls(camera, scenario, per_axis=args.grid)
        elif method == "marker":
            image = _marker_image(camera, args, scenario)
            cal = calibrate_with_marker(image, scenario, args.marker_rows, args.marker_cols,
                                        args.marker_spacing_mm * 1e-3)
        else:
            cal = fit_calibration(scenario, size, load_points(args.points, int(scenario.dim)), method="points")
        path = save_calibration(cal, args.out)
        print(f"calibration ({method}, {scenario.dim}D, {size[0]}x{size[1]}) written to {path}")
        for v in cal.views:
            x, y, w, h = v.search_region
            print(f"  view {v.name}: fit residual {v.rms_px:.3f} px, ball radius {v.ball_radius_px:.1f} px, "
                  f"search region {w}x{h} at ({x}, {y})")
        if is_sim and args.check > 0:
            err = _check(camera, cal, scenario, args.check, args.seed)
            rms = np.sqrt((err ** 2).mean(axis=0))
            axes = ", ".join(f"{a} {r:.4f}" for a, r in zip("xyz" if scenario.dim == 3 else "xy", rms, strict=True))
            print(f"  check on {len(err)} random positions: rms error {axes} mm; max {np.abs(err).max():.4f} mm")
    finally:
        camera.close()
    return 0


def _check(camera, cal, scenario, n: int, seed: int):  # type: ignore[no-untyped-def]
    """Position errors (n, D) in mm of detect + calibration at random workspace positions."""
    import numpy as np

    from pentabot.errors import PentabotError
    from pentabot.host.detector import FrameDetector
    from pentabot.host.estimator import StateEstimator

    det = FrameDetector.from_calibration(cal)
    est = StateEstimator(scenario, cal)
    rng = np.random.default_rng(seed + 7)
    c, s = np.asarray(scenario.workspace_center_m), np.asarray(scenario.workspace_size_m)
    errs = []
    for k in range(n):
        pos = c + (rng.random(len(c)) - 0.5) * s
        frame = camera.grab(pos, k * 0.01)
        det.reset()
        e = est.update(det.detect(frame.image), frame.t_capture_s)
        if not e.valid:
            raise PentabotError(f"check failed: the ball at {np.round(pos * 1e3, 1).tolist()} mm was not found")
        errs.append((e.pos_m - pos) * 1e3)
    return np.asarray(errs)
