"""One trial of a sweep, as a Ray task runs it: train (or continue) its run folder with the same
`train()` as `pentabot train`, export the best model, bench it, and record the figures.

The run folder is an ordinary one (runs/<scenario>-<algo>-<trial>/); the sweep adds
`sweep_trial.json` (status, figures per bench seed, timings) once the trial is done. After an
interruption the trial continues from its run's latest/ checkpoint (`train --resume`), or starts
again from scratch if it had written none.
"""

from __future__ import annotations

import json
import math
import shutil
import time
from pathlib import Path
from typing import Any
from collections.abc import Callable

TRIAL_FILE = "sweep_trial.json"


def trial_dir(runs_dir: Path, scenario: str, algo: str, name: str) -> Path:
    """The run folder `train()` makes for a trial (run_folder.create_run's naming)."""
    from pentabot.model.scenario import load_scenario

    return Path(runs_dir) / f"{load_scenario(scenario).name}-{algo}-{name}"


def read_trial(path: Path) -> dict[str, Any] | None:
    """A run folder's sweep record, or None if the trial has not finished."""
    f = Path(path) / TRIAL_FILE
    if not f.is_file():
        return None
    try:
        data = json.loads(f.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None  # a record cut short by a kill: the trial is redone from its checkpoint
    return data if isinstance(data, dict) else None


def run_trial(spec: dict[str, Any], report: Callable[[str, int, float], tuple[bool, str]] | None = None) -> dict:
    """Train and bench one trial described by `spec` (see runner.trial_spec); returns its record.

    `report(trial, step, score)` is called at each training-time evaluation and returns
    (stop, reason): the sweep's early stopping."""
    from pentabot.training.train import TrainOptions, train

    t0 = time.perf_counter()
    name = str(spec["name"])
    path = trial_dir(Path(spec["runs_dir"]), spec["scenario"], spec["algo"], name)
    stop_reason = ""

    def on_eval(step: int, res: Any) -> bool:
        nonlocal stop_reason
        if report is None:
            return False
        stop, why = report(name, step, float(res.score))
        if stop and not stop_reason:
            stop_reason = why
        return bool(stop)

    resumed = "new"
    if (path / "summary.json").is_file():
        resumed = "trained"  # training finished before the interruption: bench only
    else:
        if path.exists() and not (path / "latest" / "model.zip").is_file() and (path / "latest.old").is_dir():
            (path / "latest.old").rename(path / "latest")  # killed between the two renames of save_latest
        if path.exists() and readable_zip(path / "latest" / "model.zip"):
            wall_s, cpu_s = _budget_left(spec, path)
            opts = TrainOptions(resume=str(path), progress=False, on_eval=on_eval, argv=list(spec["resume_argv"]),
                                max_wall_s=wall_s, max_cpu_s=cpu_s)
            resumed = "checkpoint"
        else:
            if path.exists():
                shutil.rmtree(path)  # started but saved no (whole) checkpoint: from scratch
            opts = TrainOptions(
                scenario=spec["scenario"],
                algo=spec["algo"],
                config=spec["config_path"],
                steps_per_phase=int(spec["steps_per_phase"]),
                max_wall_s=float(spec["max_wall_min"]) * 60.0 if spec.get("max_wall_min") else None,
                max_cpu_s=float(spec["max_cpu_min"]) * 60.0 if spec.get("max_cpu_min") else None,
                seed=int(spec["seed"]),
                remap=bool(spec["remap"]),
                runs_dir=Path(spec["runs_dir"]),
                name=name,
                progress=False,
                on_eval=on_eval,
                argv=list(spec["argv"]),
            )
        train(opts)
    summary = json.loads((path / "summary.json").read_text(encoding="utf-8"))
    if summary.get("stopped_early") and not stop_reason:
        prior = read_trial(path) or {}
        stop_reason = str(prior.get("stop_reason", "stopped early"))
    t_train = time.perf_counter() - t0
    stopped = bool(summary.get("stopped_early"))
    metrics: dict[str, list[float]] = {}
    if not stopped or spec.get("bench_stopped", False):
        metrics = bench_run(path, spec)
    record = {
        "trial": name,
        "label": spec["label"],
        "key": spec["key"],
        "seed": int(spec["seed"]),
        "status": "stopped" if stopped else "finished",
        "stop_reason": stop_reason,
        "start": resumed,
        "total_steps": int(summary["total_steps"]),
        "train_wall_s": float(summary["train_wall_s"]),
        "best_score": float(summary["best_score"]),
        "trial_wall_s": time.perf_counter() - t0,
        "bench_wall_s": time.perf_counter() - t0 - t_train,
        "bench_key": spec["bench_key"],
        "metrics": metrics,
        "run": str(path),
    }
    (path / TRIAL_FILE).write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    return record


def _budget_left(spec: dict[str, Any], path: Path) -> tuple[float | None, float | None]:
    """The wall and CPU budgets (s) left to an interrupted trial: a trial's budget is its whole run's,
    not each session's, so an interruption gives it no extra training."""
    state_path = path / "latest" / "state.json"
    state = json.loads(state_path.read_text(encoding="utf-8")) if state_path.is_file() else {}
    left: list[float | None] = []
    for key, used in (("max_wall_min", "train_wall_s"), ("max_cpu_min", "train_cpu_s")):
        budget = float(spec.get(key) or 0.0) * 60.0
        left.append(max(budget - float(state.get(used, 0.0)), 1e-3) if budget else None)
    return left[0], left[1]


def readable_zip(path: Path) -> bool:
    """Whether a checkpoint's model.zip is there and whole (one cut off by a kill is started again)."""
    import zipfile

    if not path.is_file():
        return False
    try:
        with zipfile.ZipFile(path) as z:
            return "data" in z.namelist() and z.testzip() is None  # an SB3 model.zip always has "data"
    except (zipfile.BadZipFile, OSError):
        return False


def bench_run(path: Path, spec: dict[str, Any]) -> dict[str, list[float]]:
    """Export the run's model to ONNX (as it ships) and bench it: figures per bench seed."""
    from pentabot.training.export import export_run

    onnx, _ = export_run(path, path / "policy.onnx", str(spec["bench"]["model"]))
    return bench_controller(str(onnx), spec)


def bench_controller(controller: str, spec: dict[str, Any]) -> dict[str, list[float]]:
    """`pentabot bench control`'s figures (BenchResult.summary) on every bench scenario and seed, and the
    robust conditions' figures: metric name -> one value per bench seed."""
    from pentabot.sim.closed_loop import run_bench

    bench = spec["bench"]
    out: dict[str, list[float]] = {}
    for scenario in spec["bench_scenarios"]:
        for seed in bench["seeds"]:
            res = run_bench(
                scenario,
                controller,
                seed=int(seed),
                switches=int(bench["switches"]),
                dwell_s=float(bench["dwell_s"]),
                path_laps=float(bench["laps"]),
            )
            figures = res.summary()
            axes = [v for k, v in figures.items() if k.startswith("rel_error_")]
            figures["rel_error_mean"] = sum(axes) / len(axes)  # the one-number accuracy the figure plots
            for key, value in figures.items():
                out.setdefault(f"{scenario}.{key}", []).append(_finite_or_nan(value))
    robust = spec["robust"]
    if robust["conditions"]:
        from pentabot.bench.robust import DEFAULT_CONDITIONS, load_conditions, run_condition
        from pentabot.model.scenario import load_scenario

        nominal = load_scenario(spec["scenario"])
        conds = {c.name: c for c in load_conditions(DEFAULT_CONDITIONS)}
        for name in robust["conditions"]:
            cell = run_condition(
                conds[name],
                nominal,
                nominal,
                controller,
                list(range(int(robust["seeds"]))),
                int(robust["switches"]),
                float(robust["dwell_s"]),
                float(bench["laps"]),
                None,
            )
            out[f"robust.{name}.success"] = [_finite_or_nan(cell.success)]
            out[f"robust.{name}.rel_error"] = [_finite_or_nan(cell.rel_error)]
            out[f"robust.{name}.time_in_band"] = [_finite_or_nan(cell.time_in_band)]
            out[f"robust.{name}.contacts"] = [float(cell.contacts)]
    return out


def _finite_or_nan(value: Any) -> float:
    v = float(value)
    return v if math.isfinite(v) else math.nan
