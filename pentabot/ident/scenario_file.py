"""Writing a scenario file (TOML) from a Scenario: an identified rig with its per-coil field gain
(`k_scale`), R and L in [[coils]], the ball's mass and density, the fluid's `drag_scale` and the
camera's latency and noise; loadable by every command (pentabot.model.scenario.load_scenario)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from pentabot.errors import UsageError
from pentabot.model.scenario import Scenario


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        f = float(v)
        if not math.isfinite(f):
            raise UsageError(f"cannot write a non-finite number ({f}) to a scenario file")
        return repr(f)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    raise UsageError(f"cannot write {type(v).__name__} to a scenario file")


def dump_toml(data: dict[str, Any], header: str = "") -> str:
    """TOML text of a scenario dict (scalars, arrays, tables, arrays of tables)."""
    lines = [f"# {h}" if h else "#" for h in header.splitlines()] if header else []
    plain = {k: v for k, v in data.items() if not isinstance(v, dict) and not _is_table_list(v)}
    for k, v in plain.items():
        lines.append(f"{k} = {_value(v)}")
    for k, v in data.items():
        if _is_table_list(v):
            for item in v:
                lines += ["", f"[[{k}]]"] + [f"{kk} = {_value(vv)}" for kk, vv in item.items()]
    for k, v in data.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"] + [f"{kk} = {_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def _is_table_list(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)


def write_scenario(path: str | Path, scenario: Scenario, header: str = "") -> Path:
    """Write `scenario` as a scenario file (Scenario.to_dict's layout) with a comment header."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(dump_toml(scenario.to_dict(), header))
    return p
