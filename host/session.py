"""Assembling one control session (shared by `pentabot run` on a rig and `pentabot demo` in
software): the telemetry log with its header, the target schedule, and the result summary."""

from __future__ import annotations

import dataclasses
import platform
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from pentabot import __version__
from pentabot.host.control_loop import LoopResult, log_columns
from pentabot.host.telemetry_log import TelemetryLog


def telemetry_fields() -> list[str]:
    """The firmware telemetry fields logged every cycle (from the generated protocol module)."""
    from pentabot import protocol

    return [f.name for f in dataclasses.fields(protocol.Telemetry)]


def open_log(path: str | Path, scenario: Any, controller: Any, obs_dim: int, **meta: Any) -> TelemetryLog:
    """The session's crash-safe telemetry log, its header holding how the run was made."""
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
    cols = log_columns(int(scenario.dim), int(scenario.n_coils), obs_dim, telemetry_fields())
    return TelemetryLog(path, cols, header)


def schedule(reference_m: np.ndarray, period_s: float) -> Callable[[float], np.ndarray]:
    """target_at(t_s) for a reference sampled once per control period (held after its end)."""
    ref = np.asarray(reference_m, dtype=float)

    def target_at(t_s: float) -> np.ndarray:
        k = min(max(int(round(t_s / period_s)), 0), len(ref) - 1)
        return ref[k]

    return target_at


def latency_table(result: LoopResult, skip: int = 5) -> str:
    """Per-cycle time of each stage (p50, p99, max in µs), without the first `skip` warm-up cycles."""
    lines = [f"  {'stage':<22}{'p50 (us)':>10}{'p99 (us)':>10}{'max (us)':>10}"]
    names = {"detect": "detection", "estimate": "estimation + obs", "infer": "inference",
             "send": "encode + write (+ack)", "total": "total"}
    for key, label in names.items():
        v = result.timings_s.get(key, np.zeros(0))[skip:]
        v = v[np.isfinite(v)] * 1e6
        if v.size == 0:
            continue
        lines.append(f"  {label:<22}{np.percentile(v, 50):>10.0f}{np.percentile(v, 99):>10.0f}{v.max():>10.0f}")
    return "\n".join(lines)
