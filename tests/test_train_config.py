"""Training input checks.

Hyperparameter files, algorithms, scenarios and run folders fail with a clear message before training.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from pentabot.cli import main
from pentabot.errors import ConfigError, UsageError
from pentabot.training.curriculum import PAPER_PHASES, phase_at
from pentabot.training.hyperparams import HYPERPARAMS_DIR, load_hyperparams
from pentabot.training.run_folder import current_versions, open_run


@pytest.mark.parametrize("path", sorted(HYPERPARAMS_DIR.glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_hyperparameter_files_validate(path):
    algo = path.stem.split("_")[0]
    cfg = load_hyperparams(path, algo)
    assert cfg["algo"] == algo and cfg[algo]


def test_the_four_shipped_files_exist():
    names = {p.name for p in HYPERPARAMS_DIR.glob("*.yaml")}
    assert {"ppo_2d.yaml", "sac_3d.yaml", "ppo_3d.yaml", "sac_2d.yaml"} <= names


def _write(tmp_path: Path, data: dict, name: str = "hp.yaml") -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data), encoding="utf-8")
    return p


def _base(algo: str = "ppo") -> dict:
    return yaml.safe_load((HYPERPARAMS_DIR / f"{algo}_{'2d' if algo == 'ppo' else '3d'}.yaml").read_text())


def test_unknown_key_is_named(tmp_path):
    data = _base()
    data["ppo"]["learnin_rate"] = 1e-3
    with pytest.raises(ConfigError, match=r"unknown key 'ppo\.learnin_rate'"):
        load_hyperparams(_write(tmp_path, data), "ppo")


def test_wrong_type_and_range_are_named(tmp_path):
    data = _base()
    data["n_envs"] = "many"
    with pytest.raises(ConfigError, match="'n_envs' must be int"):
        load_hyperparams(_write(tmp_path, data), "ppo")
    data = _base()
    data["ppo"]["gamma"] = 1.5
    with pytest.raises(ConfigError, match="'ppo.gamma' = 1.5 is above its maximum"):
        load_hyperparams(_write(tmp_path, data), "ppo")
    data = _base("sac")
    data["sac"]["ent_coef"] = "sometimes"
    with pytest.raises(ConfigError, match="ent_coef"):
        load_hyperparams(_write(tmp_path, data), "sac")


def test_table_of_the_other_algorithm_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="'sac:' table but the algorithm is ppo"):
        load_hyperparams(_write(tmp_path, _base("sac")), "ppo")


def test_ppo_batch_larger_than_rollout_is_refused(tmp_path):
    data = _base()
    data["ppo"]["batch_size"] = data["n_envs"] * data["ppo"]["n_steps"] + 1
    with pytest.raises(ConfigError, match="batch_size"):
        load_hyperparams(_write(tmp_path, data), "ppo")


def test_malformed_yaml_is_a_config_error(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("algo: ppo\nppo: [unclosed\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="cannot parse"):
        load_hyperparams(p, "ppo")


def _cli(capsys, *argv: str) -> tuple[int, str]:
    code = main(["train", *argv, "--no-progress"])
    return code, capsys.readouterr().err


def test_cli_errors_exit_2_with_message_and_make_no_run(capsys, tmp_path):
    runs = tmp_path / "runs"
    cases = [
        (["--algo", "dqn"], "argument --algo: invalid choice: 'dqn'"),
        (["--scenario", "4d"], "4d"),
        (["--config", str(tmp_path / "missing.yaml")], "--config not found"),
        (["--steps-per-phase", "1000", "--n-envs", "0"], "argument --n-envs: must be a whole number in [1, "),
    ]
    for extra, message in cases:
        code, err = _cli(capsys, "--runs-dir", str(runs), *extra)
        assert code == 2, extra
        assert "error: " in err and message in err and err.count("\n") == 1, (extra, err)
        assert "Traceback" not in err
    assert not runs.exists() or not any(runs.iterdir())


def test_cli_config_error_names_the_key(capsys, tmp_path):
    data = _base()
    data["bogus"] = 1
    code, err = _cli(capsys, "--config", str(_write(tmp_path, data)), "--runs-dir", str(tmp_path / "runs"))
    assert code == 2 and "unknown key 'bogus'" in err


def _fake_run(tmp_path: Path, **meta_changes) -> Path:
    run = tmp_path / "2d-ppo-old"
    run.mkdir()
    meta = {**current_versions(), "scenario": "2d", "algo": "ppo", "seed": 0, "remap": True, "steps_per_phase": 1000}
    meta.update(meta_changes)
    (run / "meta.json").write_text(json.dumps(meta))
    (run / "config.yaml").write_text(yaml.safe_dump(_base()))
    return run


def test_run_folder_of_another_observation_layout_is_refused(capsys, tmp_path):
    from pentabot.model.observation import SUPPORTED_VERSIONS

    run = _fake_run(tmp_path, obs_layout_version=max(SUPPORTED_VERSIONS) + 1)
    with pytest.raises(UsageError, match="observation layout version"):
        open_run(run)
    code, err = _cli(capsys, "--resume", str(run))
    assert code == 2 and "observation layout version" in err
    code = main(["export", str(run), "--out", str(tmp_path / "x.onnx")])
    assert code == 2 and "observation layout version" in capsys.readouterr().err


def test_run_folder_of_another_package_version_or_format_is_refused(tmp_path):
    with pytest.raises(UsageError, match="pentabot version '0.0.1'"):
        open_run(_fake_run(tmp_path, pentabot_version="0.0.1"))
    other = tmp_path / "b"
    other.mkdir()
    with pytest.raises(UsageError, match="run folder format"):
        open_run(_fake_run(other, run_format=99))


def test_not_a_run_folder(tmp_path, capsys):
    code = main(["export", str(tmp_path), "--out", str(tmp_path / "x.onnx")])
    assert code == 2 and "not a run folder" in capsys.readouterr().err
    code, err = _cli(capsys, "--resume", str(tmp_path / "nope"))
    assert code == 2 and "run folder not found" in err


def test_resume_without_checkpoint_says_so(tmp_path, capsys):
    code, err = _cli(capsys, "--resume", str(_fake_run(tmp_path)))
    assert code == 2 and "no latest model" in err


def test_curriculum_phase_boundaries():
    assert PAPER_PHASES == ((0.15, 50.0), (0.10, 30.0), (0.05, 10.0))
    assert [phase_at(s, 100) for s in (0, 99, 100, 199, 200, 299, 10_000)] == [0, 0, 1, 1, 2, 2, 2]


def test_resume_refuses_other_settings(tmp_path, capsys):
    code, err = _cli(capsys, "--resume", str(tmp_path), "--n-envs", "8", "--scenario", "3d")
    assert code == 2 and "drop --scenario, --n-envs" in err


def test_a_malformed_training_load_gain_is_named(tmp_path):
    data = _base()
    data["load_adapt"] = "rate fast"
    with pytest.raises(ConfigError, match="load_adapt"):
        load_hyperparams(_write(tmp_path, data), "ppo")
    data["load_adapt"] = "rate 50 vel 0 clip 0.005 min 0.5 max 3"
    assert load_hyperparams(_write(tmp_path, data), "ppo")["load_adapt"] == data["load_adapt"]
