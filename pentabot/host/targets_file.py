"""Target files for `pentabot run`: a list of targets with a dwell time (`--targets`), or a
continuous reference path through waypoints (`--path`). TOML or YAML, validated on load.

--targets file:  targets_m = [[x, y], ...]   dwell_s = 3.0
--path file:     waypoints_m = [[x, y], ...] leg_s = 3.0   laps = 2
Every point must lie inside the scenario's workspace.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any
from collections.abc import Callable

import numpy as np

from pentabot.config import Field, load_file, validate
from pentabot.errors import ConfigError
from pentabot.model.targets import path_target_at, sequence_target_at

TARGETS_SCHEMA = {
    "targets_m": Field(list, required=True, doc="list of target positions, m, one per dwell"),
    "dwell_s": Field(float, default=3.0, min=0.05, max=3600.0, doc="time at each target, s"),
}
PATH_SCHEMA = {
    "waypoints_m": Field(list, required=True, doc="closed path through these positions, m"),
    "leg_s": Field(float, default=3.0, min=0.05, max=3600.0, doc="time from one waypoint to the next, s"),
    "laps": Field(float, default=1.0, min=0.01, max=1000.0, doc="how many times the closed path is run"),
}


def _points(value: list[Any], key: str, scenario: Any, where: str) -> np.ndarray:
    try:
        pts = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(
            f"{where}: '{key}' must be a list of [{'x, y' if scenario.dim == 2 else 'x, y, z'}] numbers"
        ) from None
    if pts.ndim != 2 or pts.shape[1] != scenario.dim or len(pts) == 0:
        raise ConfigError(
            f"{where}: '{key}' must be a non-empty list of {scenario.dim}-D points, got shape {pts.shape}"
        )
    if not np.all(np.isfinite(pts)):
        raise ConfigError(f"{where}: '{key}' has a non-finite coordinate")
    lo, hi = scenario.workspace_lo_m, scenario.workspace_hi_m
    bad = np.where(np.any((pts < lo) | (pts > hi), axis=1))[0]
    if bad.size:
        p = np.round(pts[bad[0]] * 1e3, 1).tolist()
        raise ConfigError(f"{where}: '{key}'[{bad[0]}] = {p} mm lies outside the workspace "
                          f"{np.round(lo * 1e3, 1).tolist()}..{np.round(hi * 1e3, 1).tolist()} mm")
    return pts


MAX_LENGTH_S = 86400.0  # a day: the longest schedule a file may describe (as `--duration-s`)


def _check_length(length_s: float, where: str) -> None:
    if not length_s <= MAX_LENGTH_S:
        raise ConfigError(f"{where}: the schedule lasts {length_s:.4g} s, longer than a day ({MAX_LENGTH_S:g} s): "
                          "use fewer points, a shorter dwell/leg time or fewer laps")


def targets_from_dict(data: dict[str, Any], scenario: Any, where: str) -> tuple[Callable[[float], np.ndarray], float]:
    """The contents of a `--targets` file (or the daemon's request) -> (target_at(t_s), duration_s)."""
    cfg = validate(data, TARGETS_SCHEMA, where)
    pts = _points(cfg["targets_m"], "targets_m", scenario, where)
    dwell = cfg["dwell_s"]
    _check_length(len(pts) * dwell, where)
    return (lambda t: sequence_target_at(t, pts, dwell)), len(pts) * dwell


def path_from_dict(data: dict[str, Any], scenario: Any, where: str) -> tuple[Callable[[float], np.ndarray], float]:
    """The contents of a `--path` file (or the daemon's request) -> (target_at(t_s), duration_s)."""
    cfg = validate(data, PATH_SCHEMA, where)
    pts = _points(cfg["waypoints_m"], "waypoints_m", scenario, where)
    leg = cfg["leg_s"]
    _check_length(cfg["laps"] * len(pts) * leg, where)
    return (lambda t: path_target_at(t, pts, leg)), cfg["laps"] * len(pts) * leg


def check_point(value: Any, scenario: Any, where: str) -> np.ndarray:
    """One target position (a live target move): a finite point inside the workspace, else ConfigError."""
    return _points([value], "target_m", scenario, where)[0]


def load_targets(path: str | Path, scenario: Any) -> tuple[Callable[[float], np.ndarray], float]:
    """A `--targets` file -> (target_at(t_s), duration_s)."""
    return targets_from_dict(load_file(path, "targets file"), scenario, str(path))


def load_path(path: str | Path, scenario: Any) -> tuple[Callable[[float], np.ndarray], float]:
    """A `--path` file -> (target_at(t_s), duration_s)."""
    return path_from_dict(load_file(path, "path file"), scenario, str(path))
