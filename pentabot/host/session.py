"""Assembling one control session (shared by `pentabot run` on a rig and `pentabot demo` in
software): the telemetry log with its header, the target schedule, and the result summary."""

from __future__ import annotations

import platform
import sys
import time
from pathlib import Path
from typing import Any
from collections.abc import Callable

import numpy as np

from pentabot import __version__
from pentabot.host.control_loop import LoopResult, log_columns
from pentabot.host.run_log import RunLog
from pentabot.host.telemetry_log import telemetry_fields

__all__ = ["latency_table", "open_log", "schedule", "score_trace", "stage_times_s", "telemetry_fields"]


def open_log(path: str | Path, scenario: Any, controller: Any, obs_dim: int, mcap: bool = True,
             **meta: Any) -> RunLog:
    """The session's log, its header holding how the run was made: the crash-safe CSV at
    `path` and (mcap=True) its MCAP twin next to it (same name, .mcap) for Foxglove/PlotJuggler."""
    header = {
        "pentabot_version": __version__,
        "command": " ".join(sys.argv),
        "started_unix_s": time.time(),
        "machine": platform.platform(),
        "scenario": scenario.name,
        "scenario_file": str(getattr(scenario, "source", "")),
        "dim": int(scenario.dim),
        "n_coils": int(scenario.n_coils),
        "workspace_center_m": np.asarray(scenario.workspace_center_m).tolist(),
        "workspace_size_m": np.asarray(scenario.workspace_size_m).tolist(),
        "controller": getattr(controller, "name", str(controller)),
        **meta,
    }
    extra = getattr(controller, "log_columns", None)
    cols = log_columns(int(scenario.dim), int(scenario.n_coils), obs_dim, telemetry_fields(),
                       extra=tuple(extra()) if callable(extra) else ())  # type: ignore[arg-type]
    return RunLog.open(path, cols, header, mcap=mcap)


def schedule(reference_m: np.ndarray, period_s: float) -> Callable[[float], np.ndarray]:
    """target_at(t_s) for a reference sampled once per control period (held after its end)."""
    ref = np.asarray(reference_m, dtype=float)

    def target_at(t_s: float) -> np.ndarray:
        k = min(max(int(round(t_s / period_s)), 0), len(ref) - 1)
        return ref[k]

    return target_at


def stage_times_s(result: LoopResult, key: str, skip: int = 5) -> np.ndarray:
    """One stage's time per cycle, s, without the first `skip` warm-up cycles and without the
    cycles where it did not run (NaN: a late frame's cycle ran no detection)."""
    v = np.asarray(result.timings_s.get(key, np.zeros(0)), dtype=float)[skip:]
    return v[np.isfinite(v)]


def latency_table(result: LoopResult, skip: int = 5) -> str:
    """Per-cycle time of each stage (p50, p99, max in µs), without the first `skip` warm-up cycles."""
    lines = [f"  {'stage':<22}{'p50 (us)':>10}{'p99 (us)':>10}{'max (us)':>10}"]
    names = {"detect": "detection", "estimate": "estimation", "observe": "observation", "infer": "inference",
             "send": "encode + write (+ack)", "total": "total"}
    for key, label in names.items():
        v = stage_times_s(result, key, skip) * 1e6
        if v.size == 0:
            continue
        lines.append(f"  {label:<22}{np.percentile(v, 50):>10.0f}{np.percentile(v, 99):>10.0f}{v.max():>10.0f}")
    return "\n".join(lines)


def score_trace(scenario_name: str, extent_m: np.ndarray, t_s: np.ndarray, pos_m: np.ndarray,
                meas_m: np.ndarray, target_m: np.ndarray, duty: np.ndarray, controller: str,
                seed: int = 0, latency_frames: int = 0, dwell_s: float = float("nan")) -> Any:
    """Score a closed-loop trace with the bench's metrics; a BenchResult (its report and figure).

    pos_m is what is scored (the simulator's truth when there is one, else the estimate).
    Switch starts are where the target changes, so any schedule (bench, file, path) works.
    """
    from pentabot.model.results import BenchResult
    from pentabot.model.metrics import evaluate_run, segment_starts

    t_s, pos_m, target_m = np.asarray(t_s, float), np.asarray(pos_m, float), np.asarray(target_m, float)
    starts = segment_starts(target_m) if len(target_m) else np.zeros(0, int)
    moving = len(starts) > max(10, len(target_m) // 20)  # a continuous path changes target every cycle
    mode = "path" if moving else "switch"
    metrics = evaluate_run(t_s, pos_m, target_m, np.asarray(extent_m, float),
                           starts=np.zeros(0, int) if moving else starts)
    n = len(t_s)
    return BenchResult(
        scenario=scenario_name, controller=controller, seed=seed, mode=mode, dwell_s=dwell_s, noise_m=0.0,
        latency_frames=latency_frames, extent_m=np.asarray(extent_m, float), t_s=t_s, pos_m=pos_m, meas_m=meas_m,
        target_m=target_m, duty=np.asarray(duty, float), current_a=np.zeros_like(np.asarray(duty, float)),
        contact=np.zeros(n, bool), metrics=metrics, wall_s=0.0,
    )
