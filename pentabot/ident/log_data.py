"""What identification needs from a telemetry log: per control cycle the measured position,
whether the frame was valid, and the duty the board applied; read by column name through the
host's reader (pentabot.host.telemetry_log.read_log), so column order and extra columns do not
matter.

The applied duty comes from the firmware's telemetry (`fw_applied`, PWM counts, either one
cell of space-separated counts or one column per channel `fw_applied_<i>`); a log without it
falls back to the commanded `duty_<i>`. The rig measures no coil current: the identification
model infers it from these duties through the coil's R-L lag.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pentabot import protocol
from pentabot.errors import UsageError
from pentabot.host.telemetry_log import read_log


@dataclass
class IdentData:
    """One log's cycles as arrays (K cycles, D axes, C coils)."""

    t_s: np.ndarray          # (K,)
    pos_m: np.ndarray        # (K, D) measured (the host's estimate)
    valid: np.ndarray        # (K,) bool
    duty: np.ndarray         # (K, C) applied during the period that starts at t_s
    duty_source: str         # "fw_applied" or "duty" (commanded)
    excitation: np.ndarray | None  # (K, C) the excitation part, when the log has it
    fresh: np.ndarray | None       # (K,) bool: the excitation's feedback used this cycle's measurement
    meta: dict[str, Any]
    path: str

    @property
    def period_s(self) -> float:
        """The control period, from the time stamps (median step)."""
        return float(np.median(np.diff(self.t_s))) if len(self.t_s) > 1 else float("nan")


def _float(v: str) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def load_ident_data(path: str | Path, dim: int, n_coils: int) -> IdentData:
    """Read the cycles of a telemetry log; raises UsageError naming what is missing."""
    meta, rows = read_log(path)
    rows = [r for r in rows if not r.get("event") and r.get("t_s", "") != ""]
    if not rows:
        raise UsageError(f"{path}: no control cycles in the log (only events); was the run stopped at once?")
    ax = "xyz" if dim == 3 else "xy"
    need = ["t_s"] + [f"pos_{a}_m" for a in ax]
    missing = [c for c in need if c not in rows[0]]
    if missing:
        raise UsageError(f"{path}: the log has no column '{missing[0]}'; is it a {dim}D log of `pentabot run`?")
    t = np.array([_float(r["t_s"]) for r in rows])
    pos = np.array([[_float(r[f"pos_{a}_m"]) for a in ax] for r in rows])
    valid = np.array([r.get("valid", "1") not in ("0", "False", "") for r in rows]) & np.all(np.isfinite(pos), axis=1)
    duty, source = _applied(rows, n_coils)
    if duty is None:
        missing = next(f"duty_{i}" for i in range(n_coils) if f"duty_{i}" not in rows[0])
        raise UsageError(f"{path}: the log has neither 'fw_applied' nor '{missing}': no duties to identify from")
    exc = None
    if all(f"excite_{i}" in rows[0] for i in range(n_coils)):
        exc = np.array([[_float(r[f"excite_{i}"]) for i in range(n_coils)] for r in rows])
    fresh = None
    if "excite_fresh" in rows[0]:
        fresh = np.array([r["excite_fresh"] not in ("0", "") for r in rows])
    return IdentData(t_s=t, pos_m=pos, valid=valid, duty=duty, duty_source=source, excitation=exc, fresh=fresh,
                     meta=meta, path=str(path))


def _applied(rows: list[dict[str, str]], n_coils: int) -> tuple[np.ndarray | None, str]:
    first = rows[0]
    top = float(protocol.PWM_TOP)
    if all(f"fw_applied_{i}" in first for i in range(n_coils)):
        vals = np.array([[_float(r[f"fw_applied_{i}"]) for i in range(n_coils)] for r in rows])
        if np.isfinite(vals).all():
            return vals / top, "fw_applied"
    if "fw_applied" in first:
        try:
            vals = np.array([[float(x) for x in r["fw_applied"].split()[:n_coils]] for r in rows])
            if vals.shape == (len(rows), n_coils):
                return vals / top, "fw_applied"
        except ValueError:
            pass  # a cycle without telemetry: use the commanded duties
    if all(f"duty_{i}" in first for i in range(n_coils)):
        return np.array([[_float(r[f"duty_{i}"]) for i in range(n_coils)] for r in rows]), "duty"
    return None, ""
