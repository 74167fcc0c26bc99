"""A sweep file (TOML or YAML): what to train, over which seeds and settings, and how to score it.

    base = "ppo_2d.yaml"         # a hyperparameter file (training/hyperparams/ name or a path)
    seeds = [0, 1, 2, 3, 4]
    steps_per_phase = 200000     # the curriculum's three phases: 3 x this env steps per trial
    [overrides]                  # dotted hyperparameter keys for every trial
    n_envs = 64
    max_wall_min = 0             # a wall-clock training budget per trial, minutes (0 = the steps only)
    max_cpu_min = 0              # a CPU-time one (the same computation however loaded the machine)
    [[variants]]                 # named configurations: label, and optionally base, remap, dotted keys,
    label = "remap on"           # steps_per_phase and max_wall_min of their own
    [[variants]]
    label = "remap off"
    remap = false
    [[variants]]                 # a base of another algorithm: PPO against SAC in one table
    label = "SAC"
    base = "sac_3d.yaml"
    steps_per_phase = 60000
    max_cpu_min = 4
    [grid]                       # every combination, crossed with the variants
    "ppo.learning_rate" = [3e-4, 1e-3]
    [random]                     # random search: `samples` draws from the ranges, crossed with the rest
    samples = 0
    [random.ranges]
    "randomize.mass" = [0.0, 0.3]                # uniform
    "ppo.learning_rate" = {log = [1e-4, 1e-3]}   # log-uniform
    [bench]                      # how each trial's best model is scored after training
    [robust]                     # optional `pentabot bench robust` conditions
    [early_stop]                 # rules on the training-time evaluation score

Dotted keys are checked against the hyperparameter schema (pentabot.training.hyperparams) and
every configuration is validated as `pentabot train --config` would validate it, at load time;
messages name the sweep file's key. `load_sweep` expands the file into configurations x seeds.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pentabot.config import Field, load_file, validate
from pentabot.errors import ConfigError

BASELINES = ("pid", "model")
RANDOM_KINDS = ("uniform", "log")
TRAIN_FLAGS = ("remap", "steps_per_phase", "max_wall_min", "max_cpu_min")  # a variant's keys that are train()'s options


def _seed_list(value: Any) -> str | None:
    if not isinstance(value, list) or not value:
        return "must be a non-empty list of seeds (integers >= 0)"
    if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in value):
        return "must be a list of integers >= 0"
    if len(set(value)) != len(value):
        return "lists a seed twice"
    return None


def _name_list(value: Any) -> str | None:
    if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
        return "must be a list of names"
    return None


def _baselines(value: Any) -> str | None:
    if _name_list(value):
        return "must be a list of baseline controllers"
    bad = [v for v in value if v not in BASELINES]
    return f"unknown baseline(s) {bad}; choose from {list(BASELINES)}" if bad else None


SCHEMA: dict[str, Any] = {
    "name": Field(str, default="", doc="sweep name (default: the file's stem)"),
    "base": Field(str, required=True, doc="hyperparameter file: a name in training/hyperparams/ or a path"),
    "scenario": Field(str, default="", doc="training scenario (default: the base file's)"),
    "seeds": Field(list, required=True, check=_seed_list, doc="training seeds of every configuration"),
    "steps_per_phase": Field(int, required=True, min=1, doc="env steps per curriculum phase (3 phases per trial)"),
    "remap": Field(bool, default=True, doc="action remapping (a variant may turn it off)"),
    "max_wall_min": Field(float, default=0.0, min=0.0, max=100_000.0,
                          doc="wall-clock training budget per trial, minutes (0 = the step budget only); "
                          "with it, trials of different algorithms compare per minute of training"),
    "max_cpu_min": Field(float, default=0.0, min=0.0, max=100_000.0,
                         doc="CPU-time training budget per trial, minutes (0 = none): as max_wall_min, but the "
                         "same computation for every trial however loaded the machine"),
    "cpus_per_trial": Field(int, default=1, min=1, max=256, doc="Ray CPUs each trial reserves (torch threads)"),
    "max_concurrent": Field(int, default=0, min=0, doc="trials at a time; 0 = as many as the CPUs allow"),
    "overrides": Field(dict, default={}, doc="dotted hyperparameter keys applied to every trial"),
    "variants": Field(list, default=[], doc="named configurations: [[variants]] tables with label, base, remap, keys"),
    "grid": Field(dict, default={}, doc="dotted keys -> lists of values, all combinations"),
    "random": {
        "samples": Field(int, default=0, min=0, max=10_000, doc="random draws from the ranges (0 = none)"),
        "seed": Field(int, default=0, min=0, doc="seed of the random draws"),
        "ranges": Field(dict, default={}, doc="dotted keys -> [lo, hi] (uniform) or {log = [lo, hi]}"),
    },
    "bench": {
        "scenarios": Field(list, default=[], check=_name_list, doc="bench scenarios (default: the training one)"),
        "seeds": Field(list, default=[0], check=_seed_list, doc="bench seeds each trial is scored on (mean)"),
        "switches": Field(int, default=20, min=1, max=10_000, doc="target switches per bench run"),
        "dwell_s": Field(float, default=3.0, min=0.05, doc="seconds each bench target is held"),
        "laps": Field(float, default=2.0, min=0.01, doc="laps of a continuous-path scenario (transport)"),
        "model": Field(str, default="best", choices=("best", "final"), doc="which model of the run is benched"),
        "baselines": Field(list, default=[], check=_baselines, doc="classical controllers benched alongside"),
    },
    "robust": {
        "conditions": Field(list, default=[], check=_name_list, doc="`pentabot bench robust` conditions; [] = off"),
        "seeds": Field(int, default=1, min=1, max=100, doc="bench seeds per condition"),
        "switches": Field(int, default=6, min=1, max=10_000, doc="switches per condition run"),
        "dwell_s": Field(float, default=3.0, min=0.05, doc="seconds each target is held"),
    },
    "early_stop": {
        "grace_steps": Field(int, default=0, min=0, doc="no stopping before this many env steps"),
        "median": Field(bool, default=False, doc="median stopping rule: stop a trial worse than the others' median"),
        "min_trials": Field(int, default=3, min=1, doc="median rule: other trials needed at that step"),
        "max_score": Field(float, default=0.0, min=0.0, doc="stop if the best score is still above this; 0 = off"),
        "patience": Field(int, default=0, min=0, doc="stop after this many evaluations without improvement; 0 = off"),
        "min_delta": Field(float, default=0.0, min=0.0, doc="patience rule: the improvement that counts"),
    },
}


@dataclass
class Configuration:
    """One point of the sweep (everything but the seed): a resolved hyperparameter dict and train flags."""

    label: str
    base: Path
    remap: bool
    settings: dict[str, Any]  # the dotted keys this configuration sets (overrides, variant, grid, random)
    cfg: dict[str, Any]  # the validated hyperparameters (what the run's config.yaml will hold)
    key: str = ""  # content hash: the same settings give the same trials (resume)
    algo: str = ""  # its base file's algorithm
    steps_per_phase: int = 0  # env steps per curriculum phase (3 phases)
    max_wall_min: float = 0.0  # wall-clock training budget, minutes (0 = none)
    max_cpu_min: float = 0.0  # CPU-time training budget, minutes (0 = none)

    @property
    def budget(self) -> str:
        """The training budget in words: env steps, and the wall clock or CPU time where one is set."""
        parts = [f"{3 * self.steps_per_phase:,} env steps"]
        parts += [f"{self.max_wall_min:g} min"] if self.max_wall_min else []
        parts += [f"{self.max_cpu_min:g} CPU-min"] if self.max_cpu_min else []
        return " or ".join(parts)

    @property
    def slug(self) -> str:
        text = re.sub(r"[^A-Za-z0-9._+-]+", "_", self.label).strip("_")[:48] or "config"
        return f"{text}-{self.key[:8]}"


@dataclass
class Trial:
    """One training run of the sweep: a configuration at a seed."""

    config: Configuration
    seed: int

    @property
    def name(self) -> str:
        """The run folder suffix (`pentabot train --name`)."""
        return f"{self.config.slug}-s{self.seed}"

    @property
    def algo(self) -> str:
        return self.config.algo


@dataclass
class Sweep:
    """A loaded sweep file: its settings and its trials."""

    path: Path
    name: str
    scenario: str
    algo: str  # the base file's; a variant may train another (Configuration.algo)
    steps_per_phase: int
    seeds: list[int]
    configurations: list[Configuration]
    bench: dict[str, Any]
    robust: dict[str, Any]
    early_stop: dict[str, Any]
    cpus_per_trial: int
    max_concurrent: int
    raw: dict[str, Any] = field(default_factory=dict)

    @property
    def trials(self) -> list[Trial]:
        """Seed-major: every configuration's seed 0 first, so a sweep cut short has as many seeds of each."""
        return [Trial(c, s) for s in self.seeds for c in self.configurations]

    @property
    def algos(self) -> list[str]:
        """The algorithms the configurations train, in order of first appearance."""
        return list(dict.fromkeys(c.algo for c in self.configurations))

    @property
    def budget(self) -> str:
        """The per-trial training budget in words (one, or 'per configuration' where they differ)."""
        budgets = list(dict.fromkeys(c.budget for c in self.configurations))
        return budgets[0] if len(budgets) == 1 else "a budget per configuration (" + "; ".join(budgets) + ")"

    def run_dir(self, out: Path, trial: Trial) -> Path:
        """The run folder of `trial` in the sweep folder `out`."""
        from pentabot.sweep.trial import trial_dir

        return trial_dir(Path(out) / "runs", self.scenario, trial.algo, trial.name)

    @property
    def bench_scenarios(self) -> list[str]:
        return list(self.bench["scenarios"]) or [self.scenario]

    def bench_key(self) -> str:
        """Hash of what a trial's bench figures depend on besides the model (a change re-benches)."""
        return _hash({"bench": self.bench, "scenarios": self.bench_scenarios, "robust": self.robust})


def _hash(obj: Any) -> str:
    return hashlib.sha1(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()


def flatten(table: dict[str, Any], prefix: str = "", leaf_tables: tuple[str, ...] = ()) -> dict[str, Any]:
    """Nested tables to dotted keys: {"ppo": {"gamma": x}} and {"ppo.gamma": x} are the same key.

    A table whose only key is one of `leaf_tables` (e.g. {log = [a, b]}) is a value, not a level."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        path = f"{prefix}{key}"
        if isinstance(value, dict) and not (len(value) == 1 and next(iter(value)) in leaf_tables):
            out.update(flatten(value, path + ".", leaf_tables))
        else:
            out[path] = value
    return out


def non_default(cfg: dict[str, Any], schema: dict[str, Any]) -> dict[str, Any]:
    """The settings of a resolved config that differ from the schema's defaults: what identifies a trial, so a
    hyperparameter added to the schema later (at its default) does not rename every trial of a sweep."""
    out: dict[str, Any] = {}
    for key, value in cfg.items():
        spec = schema.get(key)
        if isinstance(spec, dict) and isinstance(value, dict):
            sub = non_default(value, spec)
            if sub:
                out[key] = sub
        elif not isinstance(spec, Field) or value != spec.default:
            out[key] = value
    return out


def schema_field(schema: dict[str, Any], dotted: str) -> Field | None:
    """The Field a dotted key names in a hyperparameter schema, or None."""
    node: Any = schema
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node if isinstance(node, Field) else None


def _check_key(schema: dict[str, Any], dotted: str, where: str) -> Field:
    spec = schema_field(schema, dotted)
    if spec is None:
        tops = ", ".join(sorted(k for k in schema))
        raise ConfigError(
            f"{where}: '{dotted}' is not a hyperparameter (dotted keys into training/hyperparams files; "
            f"top-level keys: {tops})"
        )
    return spec


def _set(cfg: dict[str, Any], dotted: str, value: Any) -> None:
    *parents, leaf = dotted.split(".")
    node = cfg
    for part in parents:
        node = node.setdefault(part, {})
    node[leaf] = value


def resolve_base(base: str, sweep_path: Path) -> Path:
    """A base file: a path (relative to the sweep file or the working folder) or a training/hyperparams name."""
    from pentabot.training.hyperparams import HYPERPARAMS_DIR

    for candidate in (sweep_path.parent / base, Path(base), HYPERPARAMS_DIR / base, HYPERPARAMS_DIR / f"{base}.yaml"):
        if candidate.is_file():
            return candidate
    have = ", ".join(sorted(p.name for p in HYPERPARAMS_DIR.glob("*.yaml")))
    raise ConfigError(f"{sweep_path}: 'base' = {base!r}: no such file (shipped hyperparameter files: {have})")


def _draw(spec: Any, rng: Any, where: str) -> float:
    """One draw from a range: [lo, hi] uniform or {log = [lo, hi]} log-uniform."""
    kind, bounds = ("uniform", spec) if isinstance(spec, list) else next(iter(spec.items()))
    if kind not in RANDOM_KINDS:
        raise ConfigError(f"{where}: unknown range kind {kind!r}; use [lo, hi] or {{log = [lo, hi]}}")
    if (
        not isinstance(bounds, list)
        or len(bounds) != 2
        or not all(isinstance(b, (int, float)) and not isinstance(b, bool) for b in bounds)
        or not bounds[0] <= bounds[1]
    ):
        raise ConfigError(f"{where}: a range is [lo, hi] with lo <= hi, got {bounds!r}")
    lo, hi = float(bounds[0]), float(bounds[1])
    if kind == "log":
        if lo <= 0:
            raise ConfigError(f"{where}: a log range needs lo > 0, got {bounds!r}")
        return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))
    return float(rng.uniform(lo, hi))


def _typed(spec: Field, value: Any) -> Any:
    """An int-typed hyperparameter from a float draw or a TOML float is rounded (e.g. n_envs)."""
    if spec.type is int and isinstance(value, float) and value.is_integer():
        return int(value)
    if spec.type is int and isinstance(value, float):
        return int(round(value))
    return value


def _fmt_value(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.3g}"
    return str(value)


def load_sweep(path: str | Path) -> Sweep:
    """Read, check and expand a sweep file; every configuration is validated before anything runs."""
    import itertools

    import numpy as np

    from pentabot.training.hyperparams import load_hyperparams, schema_for, validate_hyperparams

    p = Path(path)
    raw = load_file(p, "sweep file")
    data = validate(raw, SCHEMA, where=str(p))
    where = str(p)

    base_path = resolve_base(data["base"], p)
    algo = _algo_of(base_path)
    base_cfg = load_hyperparams(base_path, algo)
    scenario = data["scenario"] or str(base_cfg["scenario"])

    overrides = flatten(data["overrides"])
    variants: list[dict[str, Any]] = []
    for i, v in enumerate(data["variants"] or [{}]):
        variants.append(_variant(v, i, data, p, base_path, algo))
    labels = [v["label"] for v in variants]
    if len(set(labels)) != len(labels):
        raise ConfigError(f"{where}: two variants have the same label; labels name the table's rows")

    grid = flatten(data["grid"])
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{where}: grid '{key}' must be a non-empty list of values")
    ranges = flatten(data["random"]["ranges"], leaf_tables=RANDOM_KINDS)
    # Every key must be a hyperparameter of every variant's algorithm (a PPO key has no meaning to SAC).
    for variant in variants:
        vschema = schema_for(variant["algo"])
        tail = "" if variant["algo"] == algo else f" (variant {variant['label']!r} trains {variant['algo']})"
        for key in overrides:
            _check_key(vschema, key, f"{where}: overrides{tail}")
        for key in variant["keys"]:
            _check_key(vschema, key, f"{where}: variants[{variant['index']}]")
        for key in grid:
            _check_key(vschema, key, f"{where}: grid{tail}")
        for key in ranges:
            _check_key(vschema, key, f"{where}: random.ranges{tail}")
    if ranges and not data["random"]["samples"]:
        raise ConfigError(f"{where}: 'random.ranges' is set but 'random.samples' is 0; say how many draws")
    rng = np.random.default_rng(int(data["random"]["seed"]))
    draws: list[dict[str, Any]] = [{}]
    if data["random"]["samples"]:
        if not ranges:
            raise ConfigError(f"{where}: 'random.samples' > 0 needs 'random.ranges'")
        draws = [
            {k: _draw(spec, rng, f"{where}: random.ranges '{k}'") for k, spec in ranges.items()}
            for _ in range(int(data["random"]["samples"]))
        ]

    configurations: list[Configuration] = []
    grid_keys = list(grid)
    for variant in variants:
        vbase, valgo = variant["base"], variant["algo"]
        vschema = schema_for(valgo)
        vcfg = load_hyperparams(vbase, valgo) if vbase != base_path else base_cfg
        for combo in itertools.product(*(grid[k] for k in grid_keys)):
            for d_i, draw in enumerate(draws):
                settings = {**overrides, **variant["keys"], **dict(zip(grid_keys, combo, strict=True)), **draw}
                cfg = copy.deepcopy(vcfg)
                for key, value in settings.items():
                    spec = _check_key(vschema, key, where)
                    settings[key] = _typed(spec, value)
                    _set(cfg, key, settings[key])
                parts = [variant["label"]] if variant["label"] else []
                parts += [f"{k}={_fmt_value(settings[k])}" for k in grid_keys]
                if draw:
                    parts.append(f"draw {d_i}")
                label = ", ".join(parts) or "base"
                try:
                    cfg = validate_hyperparams(cfg, valgo, where=f"{where} (configuration {label!r})")
                except ConfigError as exc:
                    raise ConfigError(f"{exc} (set by the sweep's overrides/variants/grid/random)") from None
                conf = Configuration(label, vbase, bool(variant["remap"]), settings, cfg, algo=valgo,
                                     steps_per_phase=variant["steps_per_phase"],
                                     max_wall_min=variant["max_wall_min"], max_cpu_min=variant["max_cpu_min"])
                identity: dict[str, Any] = {
                    "cfg": non_default(cfg, vschema), "remap": conf.remap, "scenario": scenario, "algo": valgo,
                    "steps_per_phase": conf.steps_per_phase,
                }
                for budget in ("max_wall_min", "max_cpu_min"):  # only when set: older sweeps' trials keep their names
                    if getattr(conf, budget):
                        identity[budget] = getattr(conf, budget)
                conf.key = _hash(identity)
                configurations.append(conf)
    seen: dict[str, str] = {}
    for conf in configurations:
        if conf.key in seen:
            raise ConfigError(
                f"{where}: configurations {seen[conf.key]!r} and {conf.label!r} are the same settings; drop one"
            )
        seen[conf.key] = conf.label
    _check_bench(data, scenario, where)
    return Sweep(
        path=p,
        name=data["name"] or p.stem,
        scenario=scenario,
        algo=algo,
        steps_per_phase=int(data["steps_per_phase"]),
        seeds=[int(s) for s in data["seeds"]],
        configurations=configurations,
        bench=data["bench"],
        robust=data["robust"],
        early_stop=data["early_stop"],
        cpus_per_trial=int(data["cpus_per_trial"]),
        max_concurrent=int(data["max_concurrent"]),
        raw=raw,
    )


def _variant(v: Any, i: int, data: dict[str, Any], sweep_path: Path, base_path: Path, algo: str) -> dict[str, Any]:
    """One [[variants]] table, its train options checked (its hyperparameter keys are checked by the caller)."""
    vw = f"{sweep_path}: variants[{i}]"
    if not isinstance(v, dict):
        raise ConfigError(f"{vw} must be a table (label = ..., dotted keys)")
    v = dict(v)
    label = v.pop("label", "" if not data["variants"] else f"variant {i}")
    if not isinstance(label, str):
        raise ConfigError(f"{vw}: 'label' must be a string")
    vbase = v.pop("base", None)
    if vbase is not None and not isinstance(vbase, str):
        raise ConfigError(f"{vw}: 'base' must be a file name")
    remap = v.pop("remap", data["remap"])
    if not isinstance(remap, bool):
        raise ConfigError(f"{vw}: 'remap' must be true or false")
    steps = v.pop("steps_per_phase", data["steps_per_phase"])
    if not isinstance(steps, int) or isinstance(steps, bool) or steps < 1:
        raise ConfigError(f"{vw}: 'steps_per_phase' must be an integer >= 1 (env steps per curriculum phase)")
    budgets: dict[str, float] = {}
    for key in ("max_wall_min", "max_cpu_min"):
        minutes = v.pop(key, data[key])
        if not isinstance(minutes, (int, float)) or isinstance(minutes, bool) or minutes < 0:
            raise ConfigError(f"{vw}: '{key}' must be a number of minutes >= 0 (0 = no such budget)")
        budgets[key] = float(minutes)
    path = resolve_base(vbase, sweep_path) if vbase else base_path
    return {"label": label, "base": path, "algo": _algo_of(path) if vbase else algo, "remap": remap,
            "keys": flatten(v), "steps_per_phase": int(steps), **budgets, "index": i}


def _algo_of(path: Path) -> str:
    from pentabot.training.hyperparams import ALGOS

    algo = load_file(path, "hyperparameter file").get("algo")
    if algo not in ALGOS:
        raise ConfigError(f"{path}: 'algo' must be one of {list(ALGOS)}, got {algo!r}")
    return str(algo)


def _check_bench(data: dict[str, Any], scenario: str, where: str) -> None:
    """Bench scenarios load and robust condition names exist, before the first trial."""
    from pentabot.errors import PentabotError
    from pentabot.model.scenario import load_scenario

    for name in [*data["bench"]["scenarios"], scenario]:
        try:
            load_scenario(name)
        except PentabotError as exc:
            raise ConfigError(f"{where}: bench/training scenario {name!r}: {exc}") from None
    if data["robust"]["conditions"]:
        from pentabot.bench.robust import DEFAULT_CONDITIONS, load_conditions

        known = {c.name for c in load_conditions(DEFAULT_CONDITIONS)}
        bad = [c for c in data["robust"]["conditions"] if c not in known]
        if bad:
            raise ConfigError(f"{where}: 'robust.conditions': unknown {bad}; known: {sorted(known)}")
