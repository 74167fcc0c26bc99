"""`pentabot bench vision`: detector accuracy against the simulator's ground truth (mm RMS) and
time per frame (full-view search and tracking window), plus the estimator's time."""

from __future__ import annotations

import argparse

from pentabot import cli_args as ca
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from pentabot.bench.report import Column, Table, add_json_option, emit

# image conditions: (name, noise gray levels, blur sigma px, lighting gain)
CONDITIONS = {
    "default": (3.0, 0.8, 1.0),
    "harsh": (10.0, 2.0, 0.6),
}


@dataclass
class VisionBenchResult:
    """Figures of one scenario under one image condition."""

    scenario: str
    condition: str
    frames: int
    rms_mm: np.ndarray        # (D,) per axis
    rms_total_mm: float       # sqrt(mean |error|^2)
    max_mm: float
    lost: int                 # frames the tracked run lost the ball
    full_us: tuple[float, float]    # p50, p99 of full-view detection
    track_us: tuple[float, float]   # p50, p99 of tracking-window detection
    estimate_us: tuple[float, float]


def random_walk(scenario: Any, frames: int, rng: np.random.Generator, speed_m_s: float = 0.1,
                fps: float = 100.0) -> np.ndarray:
    """(frames, D) a smooth ball path inside the workspace at up to `speed_m_s` (paper: ~0.1 m/s)."""
    c = np.asarray(scenario.workspace_center_m, dtype=float)
    half = np.asarray(scenario.workspace_size_m, dtype=float) / 2
    pos, vel = c.copy(), np.zeros_like(c)
    out = np.empty((frames, len(c)))
    dt = 1.0 / fps
    for k in range(frames):
        vel = 0.9 * vel + rng.normal(0.0, 0.3 * speed_m_s, len(c))
        n = np.linalg.norm(vel)
        if n > speed_m_s:
            vel *= speed_m_s / n
        pos = pos + vel * dt
        over = np.abs(pos - c) > half
        vel[over] *= -1
        pos = np.clip(pos, c - half, c + half)
        out[k] = pos
    return out


def bench_one(scenario_name: str, condition: str = "default", frames: int = 400, seed: int = 0) -> VisionBenchResult:
    """Calibrate the simulated camera, then detect the ball along a random path; time each step."""
    from pentabot.host.calibration import calibrate_with_balls
    from pentabot.sil.sim_camera import SimCamera
    from pentabot.host.detector import FrameDetector
    from pentabot.host.estimator import StateEstimator
    from pentabot.model.scenario import load_scenario

    scenario = load_scenario(scenario_name)
    noise, blur, lighting = CONDITIONS[condition]
    cam = SimCamera(scenario, seed=seed, noise=noise, blur=blur, lighting=lighting)
    cal = calibrate_with_balls(cam, scenario)
    det = FrameDetector.from_calibration(cal)
    full = FrameDetector.from_calibration(cal)
    est = StateEstimator(scenario, cal)
    path = random_walk(scenario, frames, np.random.default_rng(seed + 1))
    errs, t_full, t_track, t_est, lost = [], [], [], [], 0
    for k, pos in enumerate(path):
        frame = cam.grab(pos, k * 0.01)
        full.reset()
        t0 = time.perf_counter()
        full.detect(frame.image)
        t1 = time.perf_counter()
        dets = det.detect(frame.image)
        t2 = time.perf_counter()
        e = est.update(dets, frame.t_capture_s)
        t3 = time.perf_counter()
        t_full.append(t1 - t0)
        if k > 0 and all(d.tracked for d in dets):
            t_track.append(t2 - t1)
        t_est.append(t3 - t2)
        if e.valid:
            errs.append(e.pos_m - pos)
        else:
            lost += 1
    err = np.asarray(errs) * 1e3 if errs else np.full((1, scenario.dim), np.nan)

    def pct(x: list[float]) -> tuple[float, float]:
        return (float(np.percentile(x, 50) * 1e6), float(np.percentile(x, 99) * 1e6)) if x else (np.nan, np.nan)

    return VisionBenchResult(scenario_name, condition, frames, np.sqrt((err ** 2).mean(axis=0)),
                             float(np.sqrt((err ** 2).sum(axis=1).mean())), float(np.abs(err).max()), lost,
                             pct(t_full), pct(t_track), pct(t_est))


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", choices=("2d", "3d", "both"), default="both", help="rig (default both)")
    p.add_argument("--condition", choices=(*CONDITIONS, "all"), default="all",
                   help="image noise/blur/lighting: default (3, 0.8 px, 1.0) or harsh (10, 2 px, 0.6)")
    p.add_argument("--frames", type=ca.integer(1, 10**6), default=500, help="frames per run (default 500)")
    p.add_argument("--seed", type=ca.SEED, default=0)
    add_json_option(p)


def run(args: argparse.Namespace) -> int:
    from pentabot.errors import UsageError

    if args.frames < 10:
        raise UsageError("--frames must be at least 10")
    import cv2

    cv2.setNumThreads(1)   # the budget is for one core: no OpenCV worker threads
    scenarios = ("2d", "3d") if args.scenario == "both" else (args.scenario,)
    conditions = tuple(CONDITIONS) if args.condition == "all" else (args.condition,)
    table = Table(
        f"vision bench: 640x480 frames, ball on a random path at <= 100 mm/s, {args.frames} frames, seed {args.seed}\n"
        "accuracy: estimated position vs the simulator's truth after calibration; time: one core (cv2 1 thread)",
        [Column("rig", "rig"), Column("images", "images"), Column("rms_mm_per_axis", "rms mm (per axis)"),
         Column("rms_mm", "rms mm", ".4f"), Column("max_mm", "max mm", ".4f"), Column("lost", "lost"),
         Column("full_p50_us", "full p50 us", ".0f"), Column("full_p99_us", "p99", ".0f"),
         Column("track_p50_us", "track p50 us", ".0f"), Column("track_p99_us", "p99", ".0f"),
         Column("estimate_p50_us", "estim p50 us", ".0f"), Column("estimate_p99_us", "p99", ".0f")],
    )
    for s in scenarios:
        for c in conditions:
            r = bench_one(s, c, args.frames, args.seed)
            table.add(rig=s, images=c, rms_mm_per_axis=" ".join(f"{v:.4f}" for v in r.rms_mm),
                      rms_mm=r.rms_total_mm, max_mm=r.max_mm, lost=r.lost,
                      full_p50_us=r.full_us[0], full_p99_us=r.full_us[1], track_p50_us=r.track_us[0],
                      track_p99_us=r.track_us[1], estimate_p50_us=r.estimate_us[0], estimate_p99_us=r.estimate_us[1])
    emit(args, table, meta={"bench": "vision", "frames": args.frames, "seed": args.seed})
    return 0
