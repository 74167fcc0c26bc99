"""Identification on seeded synthetic rigs: truth vs estimate, and the model-based controller
from the identified file vs from the truth on the true rig (`pentabot bench ident`, the tests)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pentabot.ident.identify import Identification, identify_log
from pentabot.ident.rig import RigParams, draw_rig, dynamics_of, relative_errors
from pentabot.ident.synthetic import make_log
from pentabot.model.scenario import Scenario


@dataclass
class RigOutcome:
    """One synthetic rig: its truth, the identification, the errors and the control check."""

    seed: int
    truth: RigParams
    ident: Identification
    errors: dict[str, np.ndarray]
    control: dict[str, tuple[float, float]]   # "true" / "identified" -> (success rate, time in band)


def control_check(nominal: Scenario, truth: RigParams, identified: Scenario, seed: int,
                  switches: int = 6) -> dict[str, tuple[float, float]]:
    """The model-based controller built from the true and from the identified parameters, each
    on the true rig: (success rate, time in band)."""
    from pentabot.model.controllers.model_based import ModelBasedController
    from pentabot.sim.closed_loop import run_bench

    rig = truth.scenario(nominal)
    out = {}
    for name, scn in (("true", rig), ("identified", identified)):
        res = run_bench(rig, ModelBasedController(scn), seed=seed, switches=switches)
        out[name] = (float(res.metrics.success_rate), float(res.metrics.time_in_band))
    return out


def study_rig(nominal: Scenario, seed: int, folder: str | Path, duration_s: float = 30.0,
              switches: int = 6, check_control: bool = True) -> RigOutcome:
    """Draw rig `seed`, log an excitation run on it, identify it, compare, check control."""
    folder = Path(folder)
    truth = draw_rig(nominal, seed)
    log = folder / f"rig{seed}" / "telemetry.csv"
    make_log(nominal, truth, log, duration_s=duration_s, seed=seed)
    ident = identify_log(log, nominal)
    errors = relative_errors(ident.fit.dynamics, dynamics_of(nominal, truth))
    if not ident.fit.tau_identified:
        errors["tau"] = np.full_like(errors["tau"], np.nan)
    control = control_check(nominal, truth, ident.scenario(nominal), seed, switches) if check_control else {}
    return RigOutcome(seed, truth, ident, errors, control)


COVER_SIGMAS = 2.0  # the stated interval the coverage counts: +-2 sigma (95 % if calibrated)


def coverage(outcomes: list[RigOutcome], key: str) -> tuple[int, int]:
    """How many of the rigs' values of `key` lie within +-COVER_SIGMAS of their stated std."""
    inside = total = 0
    for o in outcomes:
        err, sd = np.asarray(o.errors[key], float), np.asarray(o.ident.fit.rel_std.get(key, []), float)
        if sd.shape != err.shape:
            continue
        ok = np.isfinite(err) & np.isfinite(sd)
        # the errors are relative to the truth, the std to the estimate: the same to first order
        inside += int(np.count_nonzero(np.abs(err[ok]) <= COVER_SIGMAS * sd[ok]))
        total += int(np.count_nonzero(ok))
    return inside, total


def summary_table(outcomes: list[RigOutcome]) -> str:
    """Per-parameter |error| median and max over the rigs (relative, latency in frames), and
    how often the truth lies within the stated +-2 sigma."""
    lines = [f"  {'parameter':<34}{'median |error|':>16}{'max |error|':>14}{'rigs':>6}"
             f"{'median sigma':>14}{'within 2 sigma':>16}"]
    labels = {"gain": "field gain per coil (k_scale)", "gnet": "net weight / effective mass",
              "tau": "coil time constant L/R", "drag": "drag (linear, per mass)",
              "latency": "camera latency, frames", "noise": "camera noise"}
    for key, label in labels.items():
        vals = np.concatenate([o.errors[key] for o in outcomes]) if outcomes else np.zeros(0)
        ok = np.isfinite(vals)
        n_rigs = sum(bool(np.all(np.isfinite(o.errors[key]))) for o in outcomes)
        if not ok.any():
            lines.append(f"  {label:<34}{'not identified':>16}{'-':>14}{n_rigs:>6}")
            continue
        a = np.abs(vals[ok])
        fmt = (lambda v: f"{v:.0f}") if key == "latency" else (lambda v: f"{v:.1%}")
        line = f"  {label:<34}{fmt(np.median(a)):>16}{fmt(a.max()):>14}{n_rigs:>6}"
        if key == "latency":
            exact = sum(bool(np.all(o.errors[key] == 0)) for o in outcomes)
            line += f"{'-':>14}{f'exact {exact}/{len(outcomes)}':>16}"
        else:
            sds = [np.asarray(o.ident.fit.rel_std[key], float) for o in outcomes if key in o.ident.fit.rel_std]
            sd_all = np.concatenate(sds) if sds else np.zeros(0)
            sd_all = sd_all[np.isfinite(sd_all)]
            inside, total = coverage(outcomes, key)
            line += (f"{(f'{np.median(sd_all):.1%}' if sd_all.size else '-'):>14}"
                     f"{(f'{inside}/{total}' if total else '-'):>16}")
        lines.append(line)
    return "\n".join(lines)
