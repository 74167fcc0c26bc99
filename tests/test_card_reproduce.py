"""Reproducible releases: every shipped card yields a config `pentabot train --config` takes and the command that
made the policy; a run records uncommitted code; the card's Reproduce section is replaced, not duplicated."""

from __future__ import annotations

import json
import shlex
import subprocess
from pathlib import Path

import pytest
import yaml

from pentabot.cli import main
from pentabot.policies import POLICY_DIR
from pentabot.training.reproduce import (
    REPRODUCE_HEADING,
    card_train_command,
    insert_section,
    reproduce_command,
    reproduce_section,
    write_card_config,
)
from pentabot.training.hyperparams import validate_hyperparams
from pentabot.training.run_folder import uncommitted_code

CARDS = sorted(POLICY_DIR.glob("*.md"))


@pytest.mark.parametrize("card", CARDS, ids=[c.stem for c in CARDS])
def test_every_card_gives_a_valid_config_and_its_command(card, tmp_path):
    path, argv = write_card_config(card.stem, tmp_path / f"{card.stem}.yaml")
    data = yaml.safe_load(path.read_text())
    assert data["algo"] in ("ppo", "sac", "tqc", "crossq") and data["net_arch"]
    recorded = card_train_command(card)
    assert argv[:2] == ["pentabot", "train"] and recorded[:2] == ["pentabot", "train"]
    if "--from" in recorded:
        assert argv == recorded  # a fine-tune keeps its source's settings
    else:
        assert argv[-2:] == ["--config", str(path)] and argv.count("--config") == 1
        assert "--seed" in argv and "--steps-per-phase" in argv


def test_train_runs_from_a_card_config(tmp_path, capsys):
    cfg = tmp_path / "ppo2d.yaml"
    assert main(["card", "config", "pentabot2d_ppo", "--out", str(cfg)]) == 0
    out = capsys.readouterr().out
    command = shlex.split(out.split("reproduce with: ", 1)[1].splitlines()[0])
    assert command[-2:] == ["--config", str(cfg)] and "--steps-per-phase" in command
    i = command.index("--steps-per-phase")
    command[i + 1] = "300"  # the card's command at a tiny budget (and 64 envs: one rollout of 2048 steps)
    i = command.index("--name")
    argv = command[2:i] + command[i + 2 :]
    code = main(["train", *argv, "--n-envs", "64", "--runs-dir", str(tmp_path / "runs"), "--name", "card",
                 "--no-progress"])
    assert code == 0
    run = tmp_path / "runs" / "2d-ppo-card"
    used = yaml.safe_load((run / "config.yaml").read_text())
    card = yaml.safe_load(cfg.read_text())
    card["n_envs"] = 64
    assert used == validate_hyperparams(card, "ppo")  # the card's settings (keys added since: their defaults)
    assert json.loads((run / "meta.json").read_text())["git_dirty"] in (True, False, None)


def test_card_config_of_unknown_policy_is_one_line(capsys):
    assert main(["card", "config", "pentabot9d_magic"]) == 2
    err = capsys.readouterr().err
    assert "no model card for pentabot9d_magic" in err and err.count("\n") == 1


def test_reproduce_section_is_replaced_not_duplicated():
    card = "# p.onnx\n\n## How it was trained\n\nx\n\n## Bench results\n\nb\n"
    sec = reproduce_section("p.onnx", ["pentabot", "train", "--seed", "0"], "abc123", False, 60.0, "2d", {})
    once = insert_section(card, sec)
    assert once.count(REPRODUCE_HEADING) == 1 and once.index(REPRODUCE_HEADING) < once.index("## Bench results")
    assert "`abc123` (clean" in once and "--config p.yaml" in once
    sec2 = reproduce_section("p.onnx", ["pentabot", "train", "--seed", "1"], "abc123", True, 60.0, "2d", {})
    twice = insert_section(once, sec2)
    assert twice.count(REPRODUCE_HEADING) == 1 and "--seed 1" in twice and "--seed 0" not in twice
    assert "code.diff" in twice and twice.endswith("## Bench results\n\nb\n")
    assert reproduce_command(["pentabot", "train", "--config", "old.yaml", "--seed", "0"], "new.yaml") == [
        "pentabot", "train", "--seed", "0", "--config", "new.yaml"]


def test_uncommitted_code_is_recorded(tmp_path):
    def git(*args: str) -> None:
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    git("config", "user.email", "t@example.org")
    git("config", "user.name", "t")
    (tmp_path / "pentabot").mkdir()
    (tmp_path / "pentabot" / "a.py").write_text("x = 1\n")
    (tmp_path / "notes.txt").write_text("not code\n")
    git("add", ".")
    git("commit", "-qm", "c")
    assert uncommitted_code(tmp_path) == ""
    (tmp_path / "notes.txt").write_text("changed, but not training code\n")
    assert uncommitted_code(tmp_path) == ""
    (tmp_path / "pentabot" / "a.py").write_text("x = 2\n")
    diff = uncommitted_code(tmp_path)
    assert diff and "+x = 2" in diff
    assert uncommitted_code(Path("/")) is None
