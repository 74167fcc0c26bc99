"""Scheduling a sweep's trials on Ray, with early stopping, resume and progress lines.

Ray's task API, not Ray Tune: a trial is a task that calls `train()` into an ordinary run
folder, so the sweep's state is its folders on disk (a finished trial has sweep_trial.json)
and a rerun of the same command, or of a sweep file with more seeds or values, keeps every
finished trial whose settings are unchanged; Tune would keep its own trial folders and
checkpoints beside the run folders and restore only an identical experiment. The early
stopping rules (stopping.py) live in one Ray actor that every trial reports to at each
training-time evaluation, so a decision needs no round trip through the driver.

On one machine `run_sweep` starts a local Ray sized to its cores (`num_cpus`); with `address`
it joins a running cluster unchanged (the run folders must then be on storage every node
sees, e.g. NFS, and pentabot installed on every node).
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from pentabot.errors import PentabotError
from pentabot.sweep.config import Sweep, Trial
from pentabot.sweep.stopping import Stopper
from pentabot.sweep.trial import readable_zip, read_trial

DONE = ("finished", "stopped")
START_ATTEMPTS = 3  # a local Ray gives its node 30 s to come up, which a loaded 2-core machine can miss


@dataclass
class Outcome:
    """What a sweep run did: the records of all its trials and baselines, and where its table went."""

    records: list[dict[str, Any]]
    baselines: dict[str, dict[str, list[float]]]
    ran: int  # trials trained (or continued) in this call
    kept: int  # trials found finished and kept
    failed: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    outputs: list[Path] = field(default_factory=list)


class _Printer:
    """Progress lines with the elapsed time: a person can follow them and a log keeps them."""

    def __init__(self, stream: TextIO | None = None) -> None:
        self.stream = stream or sys.stdout
        self.t0 = time.perf_counter()

    def __call__(self, kind: str, text: str) -> None:
        s = int(time.perf_counter() - self.t0)
        print(f"[{s // 3600:d}:{s // 60 % 60:02d}:{s % 60:02d}] {kind:<6} {text}", file=self.stream, flush=True)


def trial_spec(sweep: Sweep, trial: Trial, out: Path) -> dict[str, Any]:
    """Everything a Ray worker needs to run a trial (plain data: it is pickled to the worker)."""
    conf = trial.config
    config_path = out / "configs" / f"{conf.slug}.yaml"
    runs_dir = out / "runs"
    argv = [
        "pentabot", "train", "--scenario", sweep.scenario, "--algo", conf.algo, "--config", str(config_path),
        "--steps-per-phase", str(conf.steps_per_phase), "--seed", str(trial.seed),
        "--runs-dir", str(runs_dir), "--name", trial.name,
    ] + ([] if conf.remap else ["--no-remap"])
    argv += ["--max-wall-min", f"{conf.max_wall_min:g}"] if conf.max_wall_min else []
    argv += ["--max-cpu-min", f"{conf.max_cpu_min:g}"] if conf.max_cpu_min else []
    path = sweep.run_dir(out, trial)
    return {
        "name": trial.name,
        "label": trial.config.label,
        "key": trial.config.key,
        "seed": trial.seed,
        "scenario": sweep.scenario,
        "algo": conf.algo,
        "steps_per_phase": conf.steps_per_phase,
        "max_wall_min": conf.max_wall_min,
        "max_cpu_min": conf.max_cpu_min,
        "remap": trial.config.remap,
        "config_path": str(config_path),
        "runs_dir": str(runs_dir),
        "argv": argv,
        "resume_argv": ["pentabot", "train", "--resume", str(path)],
        "bench": sweep.bench,
        "bench_scenarios": sweep.bench_scenarios,
        "robust": sweep.robust,
        "bench_key": sweep.bench_key(),
    }


def _write_configs(sweep: Sweep, out: Path) -> None:
    """Each configuration's resolved hyperparameters, a file `pentabot train --config` takes."""
    import yaml

    folder = out / "configs"
    folder.mkdir(parents=True, exist_ok=True)
    for conf in sweep.configurations:
        header = (
            f"# sweep {sweep.name}, configuration {conf.label!r} (base {conf.base.name}, "
            f"remap {'on' if conf.remap else 'off'}); set by the sweep: {json.dumps(conf.settings)}\n"
        )
        text = header + yaml.safe_dump(conf.cfg, sort_keys=False)
        path = folder / f"{conf.slug}.yaml"
        if not path.is_file() or path.read_text(encoding="utf-8") != text:
            path.write_text(text, encoding="utf-8")


def _prior_history(sweep: Sweep, out: Path) -> dict[str, list[tuple[int, float]]]:
    """Evaluations already in the run folders (an interrupted sweep): the stopper starts from them."""
    import csv

    hist: dict[str, list[tuple[int, float]]] = {}
    for trial in sweep.trials:
        f = sweep.run_dir(out, trial) / "evals.csv"
        if f.is_file():
            with open(f, encoding="utf-8") as fh:
                rows = [(int(r["step"]), float(r["score"])) for r in csv.DictReader(fh) if r.get("score")]
            hist[trial.name] = rows
    return hist


class _StopperActor:
    """The Ray actor around a Stopper; it also keeps the evaluation events for the progress output."""

    def __init__(self, rules: dict[str, Any], history: dict[str, list[tuple[int, float]]]) -> None:
        self.stopper = Stopper(rules, history)
        self.events: list[tuple[str, int, float, bool, str]] = []

    def report(self, trial: str, step: int, score: float) -> tuple[bool, str]:
        d = self.stopper.report(trial, step, score)
        self.events.append((trial, int(step), float(score), d.stop, d.reason))
        return d.stop, d.reason

    def events_since(self, index: int) -> list[tuple[str, int, float, bool, str]]:
        return self.events[index:]


def _trial_task(spec: dict[str, Any], stopper: Any) -> dict[str, Any]:
    """The Ray task of one trial (a module-level function: workers import it by name)."""
    import ray

    from pentabot.sweep.trial import run_trial

    def report(trial: str, step: int, score: float) -> tuple[bool, str]:
        return tuple(ray.get(stopper.report.remote(trial, step, score)))  # type: ignore[return-value]

    return run_trial(spec, report)


def _baseline_task(controller: str, spec: dict[str, Any]) -> dict[str, list[float]]:
    """The Ray task benching a classical controller on the sweep's bench."""
    from pentabot.sweep.trial import bench_controller

    return bench_controller(controller, spec)


def start_ray(address: str | None, num_cpus: int | None) -> tuple[bool, str]:
    """Join `address` or start a local Ray with `num_cpus` (default: this machine's cores); reuse a running
    one (tests share one per module). Returns (whether this call started it, a description)."""
    import ray

    if ray.is_initialized():
        return False, f"the running Ray ({int(ray.cluster_resources().get('CPU', 0))} CPUs)"
    if address:
        try:
            ray.init(address=address, log_to_driver=False, configure_logging=False)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise PentabotError(
                f"--address {address}: cannot join the Ray cluster ({exc}); is `ray start` running there?"
            ) from None
        return True, f"the Ray cluster at {address} ({int(ray.cluster_resources().get('CPU', 0))} CPUs)"
    cpus = int(num_cpus or os.cpu_count() or 1)
    # The trials' stdout goes to Ray's session logs; the sweep prints its own progress lines.
    for attempt in range(START_ATTEMPTS):
        try:
            ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False, configure_logging=False)
            break
        except Exception as exc:  # Ray raises a bare Exception when its node is not up within its fixed 30 s
            ray.shutdown()
            if attempt == START_ATTEMPTS - 1:
                raise PentabotError(
                    f"the local Ray did not start in {START_ATTEMPTS} tries ({str(exc).strip().splitlines()[-1]}); "
                    "on a very busy machine retry, or start one with `ray start --head` and pass --address auto"
                ) from None
            time.sleep(2.0)
    return True, f"a local Ray with {cpus} CPUs"


def run_sweep(
    sweep: Sweep,
    out: str | Path,
    address: str | None = None,
    num_cpus: int | None = None,
    max_concurrent: int | None = None,
    stream: TextIO | None = None,
    table_only: bool = False,
) -> Outcome:
    """Run every unfinished trial of `sweep` into `out`/runs on Ray; keep finished ones; write the table.

    `table_only`: run nothing, write the table and figure of the trials finished so far (also while another
    process is running the sweep)."""
    from pentabot.sweep.table import write_outputs

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    say = _Printer(stream)
    _write_configs(sweep, out)
    (out / "sweep.json").write_text(
        json.dumps({"name": sweep.name, "file": str(sweep.path), "config": sweep.raw}, indent=2, default=str) + "\n",
        encoding="utf-8",
    )
    bench_key = sweep.bench_key()
    trials = sweep.trials
    records: dict[str, dict[str, Any]] = {}
    todo: list[Trial] = []
    for trial in trials:
        rec = read_trial(sweep.run_dir(out, trial))
        if rec and rec.get("status") in DONE and rec.get("bench_key") == bench_key:
            records[trial.name] = rec
        else:
            todo.append(trial)
    baselines = _cached_baselines(sweep, out, bench_key)
    todo_baselines = [b for b in sweep.bench["baselines"] if b not in baselines]

    t0 = time.perf_counter()
    if table_only:
        failed = []
        say("table", f"{sweep.name}: {len(records)} of {len(trials)} trials finished; {len(todo)} left out")
    elif todo or todo_baselines:
        failed = _run_on_ray(
            sweep, out, say, todo, todo_baselines, records, baselines, address, num_cpus, max_concurrent
        )
    else:
        failed = []
        say("sweep", f"{sweep.name}: all {len(trials)} trials finished before (kept); writing the table")
    ordered = [records[t.name] for t in trials if t.name in records]
    outputs = write_outputs(sweep, out, ordered, baselines)
    say("table", ", ".join(str(p) for p in outputs))
    ran = 0 if table_only else len(todo)
    return Outcome(ordered, baselines, ran, len(trials) - len(todo), failed, time.perf_counter() - t0, outputs)


def _run_on_ray(
    sweep: Sweep,
    out: Path,
    say: _Printer,
    todo: list[Trial],
    todo_baselines: list[str],
    records: dict[str, dict[str, Any]],
    baselines: dict[str, dict[str, list[float]]],
    address: str | None,
    num_cpus: int | None,
    max_concurrent: int | None,
) -> list[str]:
    """Run the unfinished trials and baselines on Ray, filling `records` and `baselines`; returns the failed ones."""
    import ray

    trials = sweep.trials
    bench_key = sweep.bench_key()
    started, where = start_ray(address, num_cpus)
    failed: list[str] = []
    try:
        cpus = int(ray.cluster_resources().get("CPU", 1))
        limit = max_concurrent or sweep.max_concurrent or max(1, cpus // sweep.cpus_per_trial)
        say(
            "sweep",
            f"{sweep.name}: {len(trials)} trials ({len(sweep.configurations)} configurations x {len(sweep.seeds)} "
            f"seeds, {sweep.budget} each), {len(records)} finished and kept, "
            f"{len(todo)} to run, {limit} at a time on {where}; folder {out}",
        )
        stopper: Any = ray.remote(_StopperActor).options(num_cpus=0).remote(
            sweep.early_stop, _prior_history(sweep, out)
        )
        trial_fn = ray.remote(_trial_task)
        base_fn = ray.remote(_baseline_task)
        pending: dict[Any, tuple[str, Any]] = {}
        queue: list[tuple[str, Any]] = [("baseline", b) for b in todo_baselines]
        queue += [("trial", t) for t in todo]
        n_events = 0
        while queue or pending:
            while queue and len(pending) < limit:
                kind, item = queue.pop(0)
                if kind == "baseline":
                    spec = trial_spec(sweep, trials[0], out) if trials else {}
                    ref = base_fn.options(num_cpus=1).remote(item, spec)
                    say("start", f"baseline {item} on the bench")
                else:
                    spec = trial_spec(sweep, item, out)
                    ref = trial_fn.options(num_cpus=sweep.cpus_per_trial).remote(spec, stopper)
                    path = sweep.run_dir(out, item)
                    whole = readable_zip(path / "latest" / "model.zip")
                    how = "from its latest checkpoint" if whole else "from scratch"
                    if (path / "summary.json").is_file():
                        how = "trained already: bench only"
                    say("start", f"{item.name} [{item.config.label}, seed {item.seed}] {how}")
                pending[ref] = (kind, item)
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
            events = ray.get(stopper.events_since.remote(n_events))
            n_events += len(events)
            for name, step, score, stop, reason in events:
                tail = f": {reason}" if stop else ""
                say("STOP" if stop else "eval", f"{name} step {step:,} score {score:.4f}{tail}")
            for ref in ready:
                kind, item = pending.pop(ref)
                try:
                    result = ray.get(ref)
                except Exception as exc:  # a trial's failure is reported and the others go on
                    label = item if kind == "baseline" else item.name
                    failed.append(str(label))
                    msg = str(exc).strip().splitlines()
                    (out / "failed").mkdir(exist_ok=True)
                    (out / "failed" / f"{label}.txt").write_text(str(exc), encoding="utf-8")
                    say("FAILED", f"{label}: {msg[-1] if msg else type(exc).__name__} (details: {out}/failed/)")
                    continue
                if kind == "baseline":
                    baselines[item] = result
                    (out / "baselines").mkdir(exist_ok=True)
                    (out / "baselines" / f"{item}.json").write_text(
                        json.dumps({"bench_key": bench_key, "metrics": result}, indent=2) + "\n", encoding="utf-8"
                    )
                    say("done", f"baseline {item}")
                    continue
                records[item.name] = result
                done = sum(1 for t in trials if t.name in records)
                say(
                    "done",
                    f"{item.name}: {result['status']} at {result['total_steps']:,} steps, "
                    f"train {result['train_wall_s']:.0f} s, trial {result['trial_wall_s']:.0f} s; {_headline(result)}"
                    f"  [{done}/{len(trials)} done, {len(pending)} running]",
                )
    finally:
        if started:
            ray.shutdown()
    return failed


def _headline(record: dict[str, Any]) -> str:
    """A few bench figures of a trial for its progress line."""
    m = record.get("metrics") or {}
    if not m:
        return "not benched"
    first = next(iter(m)).rpartition(".")[0]   # the scenario: a name, or a file path with its own dots
    errs = [k for k in m if k.startswith(f"{first}.rel_error_")]
    rel = "/".join(f"{_mean(m[k]):.4f}" for k in errs)
    succ = _mean(m.get(f"{first}.success_rate", []))
    return f"{first}: rel err {rel}, success {succ:.2f}"


def _mean(values: list[float]) -> float:
    import math

    xs = [v for v in values if math.isfinite(v)]
    return sum(xs) / len(xs) if xs else float("nan")


def _cached_baselines(sweep: Sweep, out: Path, bench_key: str) -> dict[str, dict[str, list[float]]]:
    found: dict[str, dict[str, list[float]]] = {}
    for name in sweep.bench["baselines"]:
        f = out / "baselines" / f"{name}.json"
        if f.is_file():
            try:
                data = json.loads(f.read_text(encoding="utf-8"))
            except ValueError:
                continue
            if data.get("bench_key") == bench_key:
                found[name] = data["metrics"]
    return found
