"""Loading the classical baselines' gains from gains.toml (or a user file), validated per key."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pentabot.config import Field, load_file, validate
from pentabot.errors import ConfigError
from pentabot.model.controllers.load_adapt import LoadAdaptSettings

GAINS_PATH = Path(__file__).resolve().parent / "gains.toml"


def _axes_list(value: Any) -> str | None:
    if not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and x >= 0 for x in value):
        return "must be a list of finite non-negative numbers, one per axis"
    if len(value) not in (2, 3):
        return f"must have 2 or 3 entries (one per axis), got {len(value)}"
    return None


# The motion law (motion.py: latency predictor, reference shaper), the same keys for both baselines.
LAW_SCHEMA = {
    "predict_latency": Field(
        bool, default=True, doc="predict the state over the camera latency with the commanded accelerations (Smith)"
    ),
    "predict_extra_s": Field(
        float, default=0.0, min=0.0, max=0.1,
        doc="predict this much beyond the scenario's latency, s (the hold of the duty, coil lag, a later camera)",
    ),
    "tracker_input": Field(
        bool, default=True, doc="hand the tracker the commanded (PD) acceleration of each frame interval"
    ),
    "ref_gain_1_s": Field(
        float, default=0.0, min=0.0, max=1e4, doc="reference shaper's velocity-loop gain, 1/s (0 = target steps)"
    ),
    "ref_accel_m_s2": Field(
        float, default=10.0, min=0.01, max=1e4, doc="reference acceleration limit sideways and down, m/s^2"
    ),
    "ref_up_accel_m_s2": Field(
        float, default=2.0, min=0.01, max=1e4, doc="reference acceleration limit upwards (lift margin), m/s^2"
    ),
}

# The adaptive load gain (load_adapt.py), the same keys for both baselines.
ADAPT_SCHEMA = {
    "adapt_rate_1_m_s": Field(
        float, default=0.0, min=0.0, max=1e5, doc="load-gain adaptation rate per metre of vertical error, 0 = off"
    ),
    "adapt_vel_s": Field(
        float, default=0.0, min=0.0, max=10.0, doc="weight of the up velocity in the adapted error, s"
    ),
    "adapt_err_clip_m": Field(
        float, default=0.01, min=1e-6, max=1.0, doc="per-step clip of the adapted error, m"
    ),
    "adapt_scale_max": Field(
        float, default=3.0, min=1.0, max=20.0, doc="largest load gain (duty multiplier)"
    ),
}

def _baseline_schema(ki_required: bool, integral_limit_m_s: float, damping: float, reg: float, iterations: int,
                     damping_doc: str, iterations_doc: str) -> dict[str, Field]:
    """The keys both baselines have (PD gains, integral, limits, allocation), with their own
    defaults; each adds its own on top."""
    ki_doc = "integral gain per axis, 1/s^3" + ("" if ki_required else " (default none)")
    return {
        "kp_1_s2": Field(list, required=True, doc="proportional gain per axis, 1/s^2", check=_axes_list),
        "ki_1_s3": Field(list, required=ki_required, default=None, doc=ki_doc, check=_axes_list),
        "kd_1_s": Field(list, required=True, doc="derivative gain per axis, 1/s", check=_axes_list),
        "integral_limit_m_s": Field(
            float, default=integral_limit_m_s, min=0.0, max=10.0, doc="anti-windup cap of the error integral, m s"
        ),
        "integral_zone_m": Field(
            float, default=0.005, min=0.0, max=1.0, doc="integrate only while |e| is below this, m"
        ),
        "accel_limit_m_s2": Field(
            float, default=40.0, min=0.1, max=1e4, doc="cap of the commanded acceleration per axis, m/s^2"
        ),
        "vel_filter": Field(
            float, default=0.0, min=0.0, max=0.95, doc="EMA factor of the velocity (derivative filter), 0 = none"
        ),
        "damping": Field(float, default=damping, min=0.0, max=1e6, doc=damping_doc),
        "reg": Field(float, default=reg, min=0.0, max=1e6, doc="weight of |I|^2, 1/A^2"),
        "iterations": Field(int, default=iterations, min=1, max=100, doc=iterations_doc),
        "restart_tol_rel": Field(
            float, default=0.05, min=0.0, max=10.0,
            doc="restart the allocation from the candidate starts above this force residual / weight",
        ),
        **ADAPT_SCHEMA,
        **LAW_SCHEMA,
    }


PID_SCHEMA = _baseline_schema(
    ki_required=True, integral_limit_m_s=0.01, damping=0.05, reg=1e-3, iterations=1,
    damping_doc="weight of |I - I_prev|^2, 1/A^2", iterations_doc="linearized allocation solves per control period",
)

MODEL_SCHEMA = {
    **_baseline_schema(
        ki_required=False, integral_limit_m_s=0.0, damping=0.01, reg=1e-4, iterations=6,
        damping_doc="Gauss-Newton damping, 1/A^2", iterations_doc="Gauss-Newton iterations per control period",
    ),
    "drag_feedforward": Field(bool, default=True, doc="add the modelled fluid drag to the wanted force"),
    "tol_rel": Field(float, default=0.01, min=0.0, max=1.0, doc="stop when |F(I) - F_w| < tol_rel * weight"),
}

SCHEMAS = {"pid": PID_SCHEMA, "model": MODEL_SCHEMA}


@dataclass(frozen=True)
class Gains:
    """One controller's resolved gains for one scenario (arrays per axis)."""

    kind: str  # "pid" or "model"
    table: str  # which table of the file they came from, e.g. "pid.2d"
    kp_1_s2: np.ndarray
    kd_1_s: np.ndarray
    ki_1_s3: np.ndarray  # zeros for "model"
    values: dict[str, Any]  # every validated key of the table

    def __getitem__(self, key: str) -> Any:
        return self.values[key]

    def load_adapt(self) -> LoadAdaptSettings:
        """The adaptive load gain's settings (load_adapt.LoadAdaptSettings) from the adapt_* keys."""
        v = self.values
        return LoadAdaptSettings(v["adapt_rate_1_m_s"], v["adapt_vel_s"], v["adapt_err_clip_m"], 0.5,
                                 v["adapt_scale_max"])


def load_gains(kind: str, scenario, path: str | Path | None = None) -> Gains:
    """Gains of controller `kind` ("pid"/"model") for `scenario` from `path` (default gains.toml).

    The table `[kind.<scenario name>]` is used when present, else `[kind.<dim>d]`.
    """
    if kind not in SCHEMAS:
        raise ConfigError(f"unknown controller kind {kind!r} for gains; use one of {sorted(SCHEMAS)}")
    p = Path(path) if path is not None else GAINS_PATH
    data = load_file(p, "gains file")
    unknown = set(data) - set(SCHEMAS)
    if unknown:
        raise ConfigError(f"{p}: unknown table '{sorted(unknown)[0]}' (known: {', '.join(sorted(SCHEMAS))})")
    tables = data.get(kind, {})
    if not isinstance(tables, dict):
        raise ConfigError(f"{p}: '{kind}' must be a table of per-scenario tables")
    name = scenario.name if scenario.name in tables else f"{scenario.dim}d"
    if name not in tables:
        raise ConfigError(
            f"{p}: no gains for controller '{kind}' and scenario '{scenario.name}': add a [{kind}.{name}] table"
        )
    where = str(p)
    values = validate(tables[name], SCHEMAS[kind], where=where, prefix=f"{kind}.{name}.")
    for key in ("kp_1_s2", "kd_1_s", "ki_1_s3"):
        if values.get(key) is not None and len(values[key]) != scenario.dim:
            raise ConfigError(
                f"{where}: '{kind}.{name}.{key}' has {len(values[key])} entries, scenario '{scenario.name}' has "
                f"{scenario.dim} axes"
            )
    dim = scenario.dim
    return Gains(
        kind=kind,
        table=f"{kind}.{name}",
        kp_1_s2=np.asarray(values["kp_1_s2"], float),
        kd_1_s=np.asarray(values["kd_1_s"], float),
        ki_1_s3=np.asarray(values.get("ki_1_s3") or [0.0] * dim, float),
        values=values,
    )
