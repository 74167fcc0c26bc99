"""The actor's weight average (policy_average.py): its arithmetic, the swap that evaluates it, its persistence in
latest/, and a short PPO run that scores it beside the actor and keeps the better one as best/."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from pentabot.cli import main
from pentabot.training.hyperparams import HYPERPARAMS_DIR
from pentabot.training.policy_average import AVERAGE_FILE, PolicyAverage, actor_state


def _crossq():
    from sb3_contrib import CrossQ

    return CrossQ("MlpPolicy", "Pendulum-v1", policy_kwargs={"net_arch": [16, 16]}, seed=0, device="cpu")


def _actions(policy, obs: np.ndarray) -> np.ndarray:
    policy.set_training_mode(False)
    with torch.no_grad():
        return policy.actor(torch.as_tensor(obs), deterministic=True).numpy()


def _shift_actor(policy, delta: float) -> None:
    with torch.no_grad():
        for p in policy.actor.parameters():
            p.add_(delta)


def test_average_moves_by_its_rate_and_covers_batch_renorm_statistics():
    model = _crossq()
    avg = PolicyAverage(model.policy, horizon_steps=40, n_envs=4)
    assert avg.rate == pytest.approx(0.1)
    keys = set(avg.average)
    assert all(k.startswith("actor.") for k in keys)
    # CrossQ's batch renormalization statistics are averaged with the weights
    assert any("ra_mean" in k or "running_mean" in k for k in keys)
    before = {k: v.clone() for k, v in avg.average.items()}
    _shift_actor(model.policy, 1.0)
    avg.update()
    name = next(k for k, v in before.items() if k.endswith("weight") and v.is_floating_point())
    assert torch.allclose(avg.average[name], before[name] + 0.1, atol=1e-6)
    # the critic is not part of it
    assert not any(k.startswith("critic") for k in keys)


def test_swapped_in_acts_with_the_average_and_restores_the_actor_exactly():
    model = _crossq()
    obs = np.random.default_rng(0).normal(size=(8, 3)).astype(np.float32)
    avg = PolicyAverage(model.policy, horizon_steps=1, n_envs=1)  # rate 1: the average is the last update
    original = _actions(model.policy, obs)
    _shift_actor(model.policy, 0.05)
    shifted = _actions(model.policy, obs)
    assert not np.allclose(original, shifted)
    with avg.swapped_in():  # not updated yet: the average is still the original actor
        np.testing.assert_allclose(_actions(model.policy, obs), original, atol=1e-6)
    np.testing.assert_array_equal(_actions(model.policy, obs), shifted)
    avg.update()
    with avg.swapped_in():
        np.testing.assert_allclose(_actions(model.policy, obs), shifted, atol=1e-6)


def test_save_and_load_round_trip_and_a_mismatched_file_is_not_taken(tmp_path):
    model = _crossq()
    avg = PolicyAverage(model.policy, horizon_steps=10, n_envs=2)
    _shift_actor(model.policy, 0.3)
    avg.update()
    avg.save(tmp_path)
    again = PolicyAverage(model.policy, horizon_steps=10, n_envs=2)
    assert again.load(tmp_path)
    for k, v in avg.average.items():
        assert torch.equal(again.average[k], v)
    assert not PolicyAverage(model.policy, 10, 2).load(tmp_path / "nowhere")
    from sb3_contrib import CrossQ

    wider = CrossQ("MlpPolicy", "Pendulum-v1", policy_kwargs={"net_arch": [32, 32]}, seed=0, device="cpu")
    other = PolicyAverage(wider.policy, 10, 2)
    kept = {k: v.clone() for k, v in other.average.items()}
    assert not other.load(tmp_path)
    assert all(torch.equal(other.average[k], v) for k, v in kept.items())


def test_ppo_actor_entries_exclude_the_value_network():
    from stable_baselines3 import PPO

    model = PPO("MlpPolicy", "Pendulum-v1", n_steps=64, seed=0, device="cpu")
    keys = set(actor_state(model.policy))
    assert "log_std" in keys and any(k.startswith("action_net.") for k in keys)
    assert not any(k.startswith(("value_net", "mlp_extractor.value_net")) for k in keys)


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, encoding="utf-8") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_a_run_scores_the_average_beside_the_actor_and_resumes_it(tmp_path, capsys):
    data = yaml.safe_load((HYPERPARAMS_DIR / "ppo_2d.yaml").read_text())
    data.update({"n_envs": 8, "policy_average_steps": 512, "checkpoint_every_steps": 1000})
    data["ppo"].update({"n_steps": 64, "batch_size": 256, "n_epochs": 2})
    data["eval"].update({"every_steps": 1000, "n_targets": 2, "dwell_s": 0.5})
    cfg = tmp_path / "ppo_2d_avg.yaml"
    cfg.write_text(yaml.safe_dump(data), encoding="utf-8")
    # a CPU budget stops the run short of its planned steps, as a session's end does: latest/ is resumable
    args = ["train", "--scenario", "2d", "--config", str(cfg), "--steps-per-phase", "100000", "--seed", "1",
            "--runs-dir", str(tmp_path / "runs"), "--name", "avg", "--no-progress", "--max-cpu-min", "0.1"]
    assert main(args) == 0
    run = tmp_path / "runs" / "2d-ppo-avg"
    actor, average = _rows(run / "evals.csv"), _rows(run / "evals_average.csv")
    assert [r["step"] for r in actor] == [r["step"] for r in average] and len(actor) >= 3
    # the average is another network than the actor: its scores differ
    assert any(a["score"] != b["score"] for a, b in zip(actor, average, strict=True))
    best = json.loads((run / "best" / "best.json").read_text())
    assert best["weights"] in ("actor", "average")
    scores = [float(r["score"]) for r in actor + average]
    assert best["score"] == pytest.approx(min(scores))
    assert (run / "latest" / AVERAGE_FILE).is_file()
    capsys.readouterr()
    assert main(["train", "--resume", str(run), "--no-progress", "--max-cpu-min", "0.03"]) == 0
    assert "no weight average" not in capsys.readouterr().out
    (run / "latest" / AVERAGE_FILE).unlink()
    assert main(["train", "--resume", str(run), "--no-progress", "--max-cpu-min", "0.03"]) == 0
    assert "latest/ holds no weight average" in capsys.readouterr().out


def test_resuming_a_finished_run_says_so(tmp_path, capsys, monkeypatch):
    data = yaml.safe_load((HYPERPARAMS_DIR / "ppo_2d.yaml").read_text())
    data.update({"n_envs": 8, "checkpoint_every_steps": 1000})
    data["ppo"].update({"n_steps": 64, "batch_size": 256, "n_epochs": 1})
    data["eval"].update({"every_steps": 1000, "n_targets": 1, "dwell_s": 0.5})
    cfg = tmp_path / "ppo_2d.yaml"
    cfg.write_text(yaml.safe_dump(data), encoding="utf-8")
    assert main(["train", "--scenario", "2d", "--config", str(cfg), "--steps-per-phase", "512", "--runs-dir",
                 str(tmp_path / "runs"), "--name", "done", "--no-progress"]) == 0
    capsys.readouterr()
    import pentabot.training.train as train_mod

    def no_env(*_a, **_k):  # the refusal comes before the envs and the model are built
        raise AssertionError("built the envs of a run it refuses to resume")

    monkeypatch.setattr(train_mod, "_make_env", no_env)
    code = main(["train", "--resume", str(tmp_path / "runs" / "2d-ppo-done"), "--no-progress"])
    err = capsys.readouterr().err
    assert code != 0 and "nothing to resume" in err and "--from" in err and "Traceback" not in err


def test_the_average_follows_the_actor_through_crossq_updates():
    """update() reads the actor's tensors taken at construction: training must change those in place
    (weights by the optimizer, batch-renormalization statistics by the forward pass)."""
    from sb3_contrib import CrossQ

    model = CrossQ("MlpPolicy", "Pendulum-v1", policy_kwargs={"net_arch": [16, 16]}, seed=0, device="cpu",
                   learning_starts=50, batch_size=32)
    avg = PolicyAverage(model.policy, horizon_steps=1, n_envs=1)  # rate 1: the average is the actor after update()
    model.learn(200)
    avg.update()
    now = actor_state(model.policy)
    moved = [k for k, v in now.items() if v.is_floating_point()]
    assert any("ra_mean" in k for k in moved)
    for k in moved:
        assert torch.equal(avg.average[k], now[k]), k
