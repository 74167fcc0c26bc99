"""Writing a rig's scenario file: the nominal scenario's file with the rig's per-coil field gain
(`k_scale`), R and L in its [[coils]], the ball's mass and density, the fluid's drag factor
(`drag_scale`) and the camera's latency and noise; loadable by every command
(pentabot.model.scenario.load_scenario)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from pentabot.config import load_file
from pentabot.errors import UsageError
from pentabot.ident.rig import RigParams
from pentabot.model.scenario import SCENARIO_DIR, Scenario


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


def base_dict(nominal: Scenario) -> dict[str, Any]:
    """The nominal scenario's file contents (a built-in's or the file it was loaded from)."""
    src = Path(nominal.source) if nominal.source else SCENARIO_DIR / f"{nominal.name}.toml"
    if not src.is_file():
        raise UsageError(f"the scenario's file {src} is gone: identify against a scenario file (--scenario)")
    return load_file(src)


def rig_dict(nominal: Scenario, params: RigParams, ball_density_kg_m3: float | None = None) -> dict[str, Any]:
    """The nominal scenario's contents with the rig's parameters in place."""
    data = base_dict(nominal)
    coils = [dict(c) for c in data["coils"]]
    for i, c in enumerate(coils):
        c["k_scale"] = float(params.k_scale[i])
        c["coil_r_ohm"] = float(params.coil_r_ohm[i])
        c["coil_l_h"] = float(params.coil_l_h[i])
    data["coils"] = coils
    ball = dict(data.get("ball", {}))
    ball["mass_kg"] = float(params.ball_mass_kg)
    density = ball_density_kg_m3 if ball_density_kg_m3 is not None else params.ball_mass_kg / nominal.ball_volume_m3
    ball["density_kg_m3"] = float(density)
    data["ball"] = ball
    fluid = dict(data.get("fluid", {}))
    fluid["drag_scale"] = float(params.drag_scale)
    data["fluid"] = fluid
    cam = dict(data.get("camera", {}))
    cam["latency_frames"] = int(params.latency_frames)
    cam["noise_m"] = float(min(params.noise_m, 0.01))
    data["camera"] = cam
    return data


def write_rig_scenario(path: str | Path, nominal: Scenario, params: RigParams, header: str = "",
                       ball_density_kg_m3: float | None = None) -> Path:
    """Write the rig's scenario file; returns its path."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(dump_toml(rig_dict(nominal, params, ball_density_kg_m3), header))
    return p
