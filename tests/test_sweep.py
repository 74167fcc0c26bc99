"""`pentabot sweep`: the sweep file's checks, the stopping rules, the interval, and tiny sweeps run through Ray for
real (2 workers, one Ray instance for the module): the table's rows and intervals, early stopping of a hopeless
trial (learning rate 0), resume keeping finished trials, and a trial continuing from its checkpoint."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import pytest

from pentabot.cli import main
from pentabot.errors import ConfigError
from pentabot.model.stats import t_interval, t_quantile_975, welch_interval
from pentabot.sweep.config import load_sweep
from pentabot.sweep.stopping import Stopper

# A trial of seconds: 3 x 1000 env steps on 8 envs, evaluations on 2 targets, a 2-switch bench.
TINY = """\
base = "ppo_2d.yaml"
seeds = {seeds}
steps_per_phase = 1000
max_concurrent = 2
[overrides]
n_envs = 8
checkpoint_every_steps = 500
"ppo.n_steps" = 64
"ppo.batch_size" = 256
"ppo.n_epochs" = 2
eval = {{every_steps = {every}, n_targets = 2, dwell_s = 0.5}}
[grid]
"ppo.learning_rate" = {lrs}
[bench]
switches = 2
dwell_s = 1.0
baselines = ["pid"]
{extra}
"""


def _write(tmp_path: Path, name: str = "tiny", seeds: str = "[0, 1]", lrs: str = "[1e-3, 3e-3]",
           every: int = 1000, extra: str = "", top: str = "") -> Path:
    """The TINY sweep; `extra` goes after its [bench] table, `top` among its top-level keys."""
    p = tmp_path / f"{name}.toml"
    text = TINY.format(seeds=seeds, lrs=lrs, every=every, extra=extra)
    p.write_text(text.replace("max_concurrent = 2\n", f"max_concurrent = 2\n{top}\n"), encoding="utf-8")
    return p


# ---- no Ray: the file, the rules, the interval ---------------------------------------------------------------


def test_expands_grid_variants_and_seeds(tmp_path):
    extra = '[[variants]]\nlabel = "on"\n[[variants]]\nlabel = "off"\nremap = false\n"randomize.mass" = 0.2\n'
    sweep = load_sweep(_write(tmp_path, extra=extra))
    assert [c.label for c in sweep.configurations] == [
        "on, ppo.learning_rate=0.001", "on, ppo.learning_rate=0.003",
        "off, ppo.learning_rate=0.001", "off, ppo.learning_rate=0.003",
    ]
    off = sweep.configurations[2]
    assert off.remap is False and off.cfg["randomize"]["mass"] == 0.2 and off.cfg["ppo"]["learning_rate"] == 1e-3
    assert off.cfg["n_envs"] == 8 and off.cfg["eval"]["n_targets"] == 2
    assert len(sweep.trials) == 8 and [t.seed for t in sweep.trials[:4]] == [0, 0, 0, 0]  # seed-major
    assert len({t.name for t in sweep.trials}) == 8
    again = load_sweep(_write(tmp_path, extra=extra))
    assert [c.key for c in again.configurations] == [c.key for c in sweep.configurations]  # resume finds them


def test_trial_key_ignores_keys_at_their_default(tmp_path):
    """A hyperparameter added to the schema later, at its default, must not rename (and so retrain) every trial."""
    from pentabot.sweep.config import non_default
    from pentabot.training.hyperparams import schema_for

    sweep = load_sweep(_write(tmp_path))
    cfg = sweep.configurations[0].cfg
    slim = non_default(cfg, schema_for("ppo"))
    assert slim["n_envs"] == 8 and slim["ppo"]["learning_rate"] == 1e-3
    assert "actor_warmup_steps" not in slim and "normalize_obs" not in slim  # at their defaults
    assert non_default(slim, schema_for("ppo")) == slim


def test_a_variant_trains_another_algorithm_on_its_own_budget(tmp_path):
    """PPO against SAC in one sweep: each configuration keeps its algorithm, step budget and wall budget, and the
    trial is trained with them (--algo, --steps-per-phase, --max-wall-min) into a folder named by its algorithm."""
    from pentabot.sweep.runner import trial_spec

    extra = ('[[variants]]\nlabel = "PPO"\n"ppo.n_steps" = 64\n"ppo.batch_size" = 256\n'
             '[[variants]]\nlabel = "SAC"\nbase = "sac_2d.yaml"\n'
             'steps_per_phase = 300\nmax_wall_min = 1\n"sac.batch_size" = 64\n')
    text = TINY.replace('"ppo.n_steps" = 64\n"ppo.batch_size" = 256\n"ppo.n_epochs" = 2\n', "")
    text = text.replace('[grid]\n"ppo.learning_rate" = {lrs}\n', "")
    p = tmp_path / "mixed.toml"
    text = text.replace("max_concurrent = 2\n", "max_concurrent = 2\nmax_wall_min = 2.5\n")
    p.write_text(text.format(seeds="[0, 1]", every=1000, lrs="", extra=extra), encoding="utf-8")
    sweep = load_sweep(p)
    ppo, sac = sweep.configurations
    assert (ppo.algo, ppo.steps_per_phase, ppo.max_wall_min) == ("ppo", 1000, 2.5)
    assert (sac.algo, sac.steps_per_phase, sac.max_wall_min) == ("sac", 300, 1.0)
    assert sac.cfg["sac"]["batch_size"] == 64 and sac.cfg["n_envs"] == 8 and "ppo" not in sac.cfg
    assert sweep.algos == ["ppo", "sac"] and "900 env steps or 1 min" in sweep.budget
    spec = trial_spec(sweep, sweep.trials[1], tmp_path / "out")
    argv = spec["argv"]
    assert argv[argv.index("--algo") + 1] == "sac" and argv[argv.index("--steps-per-phase") + 1] == "300"
    assert argv[argv.index("--max-wall-min") + 1] == "1" and spec["max_wall_min"] == 1.0
    assert sweep.run_dir(tmp_path / "out", sweep.trials[1]).name.startswith("2d-sac-SAC")
    # a key of one algorithm given to every configuration is refused, naming the variant it cannot apply to
    bad = tmp_path / "bad.toml"
    bad.write_text(p.read_text().replace("[overrides]\n", '[overrides]\n"ppo.n_epochs" = 2\n'), encoding="utf-8")
    with pytest.raises(ConfigError, match=r"overrides \(variant 'SAC' trains sac\): 'ppo.n_epochs' is not a"):
        load_sweep(bad)


def test_a_wall_budget_renames_trials_only_when_set(tmp_path):
    """max_wall_min = 0 is the old behaviour: the trials of a sweep written before keep their names (resume)."""
    plain = load_sweep(_write(tmp_path, name="a"))
    zero = load_sweep(_write(tmp_path, name="b", top="max_wall_min = 0"))
    timed = load_sweep(_write(tmp_path, name="c", top="max_wall_min = 3"))
    assert [c.key for c in zero.configurations] == [c.key for c in plain.configurations]
    assert not {c.key for c in timed.configurations} & {c.key for c in plain.configurations}
    with pytest.raises(ConfigError, match=r"variants\[0\]: 'max_wall_min' must be a number of minutes"):
        load_sweep(_write(tmp_path, name="d", extra='[[variants]]\nmax_wall_min = "long"'))


def test_an_interrupted_trial_gets_only_the_budget_it_has_left(tmp_path):
    """A trial's time budget is its whole run's: resuming after a kill must not hand it a fresh one."""
    from pentabot.sweep.trial import _budget_left

    (tmp_path / "latest").mkdir()
    (tmp_path / "latest" / "state.json").write_text(json.dumps({"train_wall_s": 150.0, "train_cpu_s": 100.0}))
    assert _budget_left({"max_wall_min": 3.0, "max_cpu_min": 2.0}, tmp_path) == (30.0, 20.0)
    assert _budget_left({"max_wall_min": 0.0}, tmp_path) == (None, None)
    wall, _ = _budget_left({"max_wall_min": 1.0}, tmp_path)
    assert wall is not None and 0 < wall < 0.01  # spent: stop at once (with its final evaluation)


def test_a_trial_on_a_cpu_budget_ends_in_time_and_is_benched(tmp_path):
    """A CPU budget (as a wall one, the same callback) ends training long before the step budget; the trial
    still counts as finished and is benched, and its run records the CPU time it used."""
    from pentabot.sweep.runner import _write_configs, trial_spec
    from pentabot.sweep.trial import run_trial

    sweep = load_sweep(_write(tmp_path, seeds="[0]", lrs="[1e-3]", top="max_cpu_min = 0.05"))
    sweep.configurations[0].steps_per_phase = 10_000_000
    _write_configs(sweep, tmp_path / "out")
    spec = trial_spec(sweep, sweep.trials[0], tmp_path / "out")
    record = run_trial(spec)
    assert record["status"] == "finished" and 0 < record["total_steps"] < 30_000_000
    assert record["train_wall_s"] < 60 and record["metrics"]["2d.success_rate"]
    summary = json.loads((Path(record["run"]) / "summary.json").read_text())
    assert 3.0 <= summary["train_cpu_s"] < 60  # 0.05 CPU-min used before it stopped


def test_random_draws_are_seeded_and_in_range(tmp_path):
    extra = (
        '[random]\nsamples = 3\nseed = 4\nranges = {"randomize.k" = [0.0, 0.2], "ppo.gamma" = {log = [0.9, 0.99]}}\n'
    )
    a = load_sweep(_write(tmp_path, lrs="[1e-3]", extra=extra))
    b = load_sweep(_write(tmp_path, lrs="[1e-3]", extra=extra))
    ks = [c.cfg["randomize"]["k"] for c in a.configurations]
    assert len(ks) == 3 and all(0.0 <= k <= 0.2 for k in ks) and len(set(ks)) == 3
    assert all(0.9 <= c.cfg["ppo"]["gamma"] <= 0.99 for c in a.configurations)
    assert ks == [c.cfg["randomize"]["k"] for c in b.configurations]


@pytest.mark.parametrize(
    "extra, lrs, message",
    [
        ("bogus = 1", "[1e-3]", "unknown key 'bench.bogus'"),
        ('[[variants]]\n"ppo.learnin_rate" = 1.0', "[1e-3]", "'ppo.learnin_rate' is not a hyperparameter"),
        ("", "[-1.0]", "'ppo.learning_rate' = -1.0 is below its minimum"),
        ("", "[]", "grid 'ppo.learning_rate' must be a non-empty list"),
        ("[early_stop]\npatience = -1", "[1e-3]", "'early_stop.patience' = -1 is below its minimum"),
        ('[robust]\nconditions = ["moon gravity"]', "[1e-3]", "'robust.conditions': unknown ['moon gravity']"),
        ("[random]\nsamples = 2", "[1e-3]", "'random.samples' > 0 needs 'random.ranges'"),
    ],
)
def test_bad_sweep_files_name_the_key(tmp_path, extra, lrs, message):
    with pytest.raises(ConfigError) as exc:
        load_sweep(_write(tmp_path, lrs=lrs, extra=extra))
    assert message in str(exc.value), str(exc.value)
    assert str(tmp_path) in str(exc.value)


def test_cli_bad_file_is_one_line(tmp_path, capsys):
    code = main(["sweep", str(_write(tmp_path, lrs="[1e-3]", extra="steps = 3")), "--dry-run"])
    err = capsys.readouterr().err
    assert code == 2 and "unknown key 'bench.steps'" in err and err.count("\n") == 1 and "Traceback" not in err


def test_help_teaches_with_an_example(capsys):
    assert main(["sweep", "--help"]) == 0
    out = capsys.readouterr().out
    assert "example:" in out and "[[variants]]" in out and "--address" in out and "kill -9" in out


def test_stopping_rules():
    flat = Stopper({"patience": 2})
    assert [flat.report("a", s, 0.4).stop for s in (1, 2, 3)] == [False, False, True]
    improving = Stopper({"patience": 2})
    assert not any(improving.report("a", s, 0.5 - 0.01 * s).stop for s in range(1, 8))
    bar = Stopper({"max_score": 0.3, "grace_steps": 2})
    assert [bar.report("a", s, 0.35).stop for s in (1, 2)] == [False, True]
    med = Stopper({"median": True, "min_trials": 2})
    for t, score in (("good1", 0.1), ("good2", 0.12)):
        med.report(t, 10, score)
    assert med.report("bad", 10, 0.3).stop
    assert not med.report("fine", 10, 0.11).stop
    assert not Stopper({"median": True, "min_trials": 2}).report("first", 10, 9.0).stop  # no one to compare with


def test_t_interval_matches_scipy():
    stats = pytest.importorskip("scipy.stats")
    for df in (1, 4, 9, 30, 31, 60, 200):
        assert t_quantile_975(df) == pytest.approx(float(stats.t.ppf(0.975, df)), abs=2e-4)
    iv = t_interval([1.0, 2.0, 3.0, 4.0, float("nan")])
    lo, hi = stats.t.interval(0.95, 3, loc=2.5, scale=stats.sem([1.0, 2.0, 3.0, 4.0]))
    assert iv.n == 4 and iv.mean == 2.5
    assert iv.lo == pytest.approx(lo, abs=1e-3) and iv.hi == pytest.approx(hi, abs=1e-3)
    assert t_interval([2.0]).n == 1 and math.isnan(t_interval([2.0]).lo) and t_interval([]).format() == "n/a"


def test_welch_interval_of_a_difference():
    stats = pytest.importorskip("scipy.stats")
    a, b = [1.0, 1.2, 0.9, 1.1, 1.05], [0.5, 0.7, 0.65, 0.4, 0.6]
    iv = welch_interval(a, b)
    ref = stats.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
    assert iv.mean == pytest.approx(sum(a) / 5 - sum(b) / 5)
    assert iv.lo <= ref.low + 1e-9 and iv.hi >= ref.high - 1e-9  # df rounded down: never narrower
    assert iv.hi - iv.lo == pytest.approx(ref.high - ref.low, rel=0.05) and iv.lo > 0
    one = welch_interval(a, [0.5])  # a reference value: a's own t-interval, shifted
    own = t_interval(a)
    assert one.lo == pytest.approx(own.lo - 0.5) and one.hi == pytest.approx(own.hi - 0.5)
    flip = welch_interval([0.5], a)
    assert flip.lo == pytest.approx(0.5 - own.hi) and flip.hi == pytest.approx(0.5 - own.lo)


def test_trial_continues_from_its_checkpoint(tmp_path):
    """An interrupted trial (here: interrupted at its second evaluation) continues from latest/, not from 0."""
    from pentabot.sweep.runner import trial_spec
    from pentabot.sweep.trial import run_trial

    sweep = load_sweep(_write(tmp_path, seeds="[0]", lrs="[1e-3]", every=500))
    from pentabot.sweep.runner import _write_configs

    _write_configs(sweep, tmp_path / "out")
    spec = trial_spec(sweep, sweep.trials[0], tmp_path / "out")

    def interrupt(trial, step, score):
        if step >= 1000:
            raise KeyboardInterrupt
        return False, ""

    with pytest.raises(KeyboardInterrupt):
        run_trial(spec, interrupt)
    run = Path(spec["runs_dir"]) / f"2d-ppo-{spec['name']}"
    saved = json.loads((run / "latest" / "state.json").read_text())["num_timesteps"]
    assert 1000 <= saved < 3000 and not (run / "summary.json").exists()
    record = run_trial(spec)
    assert record["start"] == "checkpoint" and record["status"] == "finished" and record["total_steps"] >= 3000
    assert (run / "command.txt").read_text().count("pentabot train") == 2  # the run and its --resume
    assert record["metrics"]["2d.success_rate"] and (run / "policy.onnx").is_file()


# ---- through Ray ----------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def ray_2_workers():
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield ray
    ray.shutdown()


def _table(out: Path) -> dict[str, dict[str, str]]:
    with open(out / "table.csv", encoding="utf-8") as f:
        return {row["configuration"]: row for row in csv.DictReader(f)}


@pytest.mark.slow
def test_sweep_table_and_resume(ray_2_workers, tmp_path):
    from pentabot.sweep.runner import run_sweep

    out = tmp_path / "out"
    first = run_sweep(load_sweep(_write(tmp_path, seeds="[0]")), out)  # a subset: seed 0 only
    assert first.ran == 2 and first.kept == 0 and not first.failed
    kept = {r["trial"]: r for r in first.records}
    assert all(r["status"] == "finished" for r in kept.values())

    second = run_sweep(load_sweep(_write(tmp_path, seeds="[0, 1]")), out)  # rerun with all seeds
    assert second.kept == 2 and second.ran == 2 and len(second.records) == 4
    for r in second.records:
        if r["trial"] in kept:
            assert json.dumps(r, sort_keys=True) == json.dumps(kept[r["trial"]], sort_keys=True)  # kept, not retrained
    assert len(list((out / "runs").iterdir())) == 4
    third = run_sweep(load_sweep(_write(tmp_path, seeds="[0, 1]")), out)  # nothing left: the table only
    assert third.ran == 0 and third.kept == 4
    for r in second.records:
        run = Path(r["run"])
        assert (run / "meta.json").is_file() and (run / "best" / "model.zip").is_file()  # ordinary run folders
        assert "--config" in (run / "command.txt").read_text()

    table = _table(out)
    assert set(table) == {"ppo.learning_rate=0.001", "ppo.learning_rate=0.003", "PID"}
    for label in ("ppo.learning_rate=0.001", "ppo.learning_rate=0.003"):
        row = table[label]
        assert row["finished"] == "2" and row["2d.rel_error_x.n"] == "2"
        for metric in ("2d.rel_error_x", "2d.rel_error_y", "2d.time_in_band", "train.best_score"):
            lo, mean, hi = (float(row[f"{metric}.{s}"]) for s in ("lo95", "mean", "hi95"))
            assert math.isfinite(lo) and math.isfinite(hi) and lo <= mean <= hi, (label, metric)
    assert table["PID"]["kind"] == "baseline" and float(table["PID"]["2d.rel_error_x.mean"]) < 0.2
    md = (out / "table.md").read_text()
    assert "ppo.learning_rate=0.003 | 2/2 |" in md and "95 % interval" in md
    assert (out / "figure.png").stat().st_size > 10_000
    assert "**2d: differences**" in md and "| ppo.learning_rate=0.001 | PID |" in md

    from pentabot.sweep.report import write_report_section

    report = write_report_section(load_sweep(_write(tmp_path, seeds="[0, 1]")), out, tmp_path / "report", "cmd")
    text = report.read_text()
    assert "## 4. Comparisons over seeds (`pentabot sweep`)" in text and "ppo.learning_rate=0.003 | 2/2 |" in text
    assert (tmp_path / "report" / "sweep-tiny.png").is_file()


@pytest.mark.slow
def test_early_stopping_stops_a_hopeless_trial(ray_2_workers, tmp_path):
    from pentabot.sweep.runner import run_sweep

    extra = "[early_stop]\npatience = 2\n"
    sweep = load_sweep(_write(tmp_path, name="hopeless", seeds="[0]", lrs="[0.0, 3e-3]", every=500, extra=extra))
    outcome = run_sweep(sweep, tmp_path / "out")
    by_lr = {r["label"]: r for r in outcome.records}
    dead = by_lr["ppo.learning_rate=0"]
    assert dead["status"] == "stopped" and "no improvement over 2 evaluations" in dead["stop_reason"]
    assert dead["total_steps"] < 3 * sweep.steps_per_phase and not dead["metrics"]
    assert json.loads((Path(dead["run"]) / "summary.json").read_text())["stopped_early"] is True
    assert "(1 stopped)" in (tmp_path / "out" / "table.md").read_text()


def test_latest_checkpoint_survives_a_kill_while_saving(tmp_path):
    """save_latest writes latest.partial/ and renames it: dying in the middle leaves the previous latest/ whole."""
    from pentabot.training.callbacks import CheckpointCallback

    class Run:
        def model_dir(self, kind):
            return tmp_path / kind

    class Progress:
        def train_wall_s(self):
            return 1.0

        def train_cpu_s(self):
            return 0.5

    calls = []

    def save(folder, replay=False):
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "model.zip").write_text(f"model {len(calls)}")
        calls.append(folder)
        if len(calls) == 2:
            raise KeyboardInterrupt  # the process is stopped half-way through the second save

    progress: Any = Progress()  # the one method save_latest uses
    ckpt = CheckpointCallback(Run(), save, 100, progress)
    ckpt.save_latest(100)
    assert (tmp_path / "latest" / "model.zip").read_text() == "model 0"
    with pytest.raises(KeyboardInterrupt):
        ckpt.save_latest(200)
    assert (tmp_path / "latest" / "model.zip").read_text() == "model 0"
    assert json.loads((tmp_path / "latest" / "state.json").read_text())["num_timesteps"] == 100
    calls.append("x")  # the third save goes through and replaces latest/ (and clears the partial one)
    ckpt.save_latest(300)
    assert json.loads((tmp_path / "latest" / "state.json").read_text())["num_timesteps"] == 300
    assert sorted(p.name for p in tmp_path.iterdir()) == ["latest"]


def test_progress_line_names_a_scenario_given_as_a_file():
    """A trial's progress line finds its figures when the bench scenario is a .toml path (dots in its name)."""
    from pentabot.sweep.runner import _headline

    scn = "training/scenarios/3d_band.toml"
    record = {"metrics": {f"{scn}.rel_error_x": [0.01], f"{scn}.rel_error_y": [0.02], f"{scn}.success_rate": [1.0],
                          "robust.latency 3.success": [0.5]}}
    assert _headline(record) == f"{scn}: rel err 0.0100/0.0200, success 1.00"
    assert _headline({"metrics": {"2d.rel_error_x": [0.03], "2d.success_rate": [0.5]}}) == \
        "2d: rel err 0.0300, success 0.50"


def test_figure_has_a_panel_per_robust_condition(tmp_path, monkeypatch):
    """The sweep figure shows each [robust] condition's time in band beside the nominal bench (where
    configurations differ that the nominal bench hides), in rows of five panels."""
    from pentabot.extras import pyplot
    from pentabot.sweep import table

    conds = ["nominal", "latency 3"]
    sweep = load_sweep(_write(tmp_path, extra=f"[robust]\nconditions = {json.dumps(conds)}"))
    sc = sweep.bench_scenarios[0]
    records = []
    for i, conf in enumerate(sweep.configurations):
        for seed in sweep.seeds:
            metrics = {f"{sc}.{m}": [0.02 + 0.01 * i] for m in ("rel_error_mean", "success_rate", "time_in_band",
                                                                "contact_steps")}
            metrics.update({f"robust.{c}.time_in_band": [0.5 + 0.1 * i + 0.01 * seed] for c in conds})
            records.append({"key": conf.key, "seed": seed, "status": "finished", "metrics": metrics,
                            "run": str(tmp_path / "none"), "train_wall_s": 1.0, "total_steps": 10, "best_score": 0.0})
    rows = table.summarize(sweep, records, {})
    plt = pyplot("test")
    titles: list[str] = []
    real_savefig = plt.Figure.savefig

    def keep_titles(fig, *args, **kwargs):
        titles.extend(ax.get_title() for ax in fig.axes if ax.get_visible())
        return real_savefig(fig, *args, **kwargs)

    monkeypatch.setattr(plt.Figure, "savefig", keep_titles)
    table.plot(tmp_path / "figure.png", sweep, rows, records)
    assert (tmp_path / "figure.png").is_file()
    assert "nominal: in 5% band %" in titles and "latency 3: in 5% band %" in titles
    assert len(titles) == 4 + len(conds) + 1   # the nominal bench's four, the cells', the training curves
