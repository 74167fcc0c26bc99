"""SAC's critic pre-training and BC pull toward the copied actor (pentabot.training.regularized_sac): the config
keys validate with named-key errors, the actor stays frozen while only the critics learn, the BC term pulls the
actor back to the reference, the copied actor acts before learning_starts, and the Q-vs-return check is right."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from pentabot.errors import ConfigError
from pentabot.training.hyperparams import HYPERPARAMS_DIR, load_hyperparams, validate_hyperparams
from pentabot.training.regularized_sac import bc_weight_at, q_versus_returns


def _robust() -> dict:
    return yaml.safe_load((HYPERPARAMS_DIR / "sac_3d_robust.yaml").read_text())


def test_the_shipped_warm_start_file_validates():
    cfg = load_hyperparams(HYPERPARAMS_DIR / "sac_3d_robust.yaml", "sac")
    assert cfg["sac"]["start_actions"] == "policy"
    assert cfg["sac"]["bc_weight_start"] > cfg["sac"]["bc_weight_end"] > 0
    assert cfg["eval"]["best_from_steps"] == cfg["actor_warmup_steps"]


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"init_policy": ""}, r"sac\.bc_weight_start"),
        ({"sac": {"bc_weight_end": 1000.0}}, r"sac\.bc_weight_end"),
        ({"actor_warmup_steps": 0}, r"sac\.critic_warmup_gradient_steps"),
        ({"sac": {"start_actions": "random"}}, r"sac\.start_actions"),
        ({"sac": {"bc_decay_steps": -1}}, r"sac\.bc_decay_steps"),
        ({"eval": {"best_from_steps": -5}}, r"eval\.best_from_steps"),
    ],
)
def test_bad_warm_start_options_name_the_key(change, needle):
    data = _robust()
    for key, value in change.items():
        if isinstance(value, dict):
            data[key].update(value)
        else:
            data[key] = value
    with pytest.raises(ConfigError, match=needle):
        validate_hyperparams(data, "sac", where="hp.yaml")


def test_the_bc_weight_decays_from_start_to_end():
    assert bc_weight_at(0, 30.0, 3.0, 100) == pytest.approx(30.0)
    assert bc_weight_at(50, 30.0, 3.0, 100) == pytest.approx(np.sqrt(30.0 * 3.0))  # geometric
    assert bc_weight_at(500, 30.0, 3.0, 100) == pytest.approx(3.0)
    assert bc_weight_at(25, 8.0, 0.0, 100) == pytest.approx(6.0)  # linear to 0
    assert bc_weight_at(10, 0.0, 0.0, 100) == 0.0


def _model(tmp_path: Path, seed: int = 0, **sac: object):
    from pentabot.training.train import TrainOptions, _make_env, _new_model, _prepare
    from pentabot.training.warm_start import actor_from_onnx, resolve_policy

    data = _robust()
    data.update({"n_envs": 4})
    data["sac"].update({"buffer_size": 4000, "batch_size": 32, "learning_starts": 50, **sac})
    cfg = tmp_path / "hp.yaml"
    cfg.write_text(yaml.safe_dump(data), encoding="utf-8")
    p = _prepare(TrainOptions(scenario="3d", algo="sac", config=str(cfg), runs_dir=tmp_path, seed=seed))
    env = _make_env(p)
    model = _new_model(p, env, tmp_path / "tb")
    actor_from_onnx(model, resolve_policy(p.cfg["init_policy"]), log_std_init=float(data["sac"]["log_std_init"]))
    model.set_reference_from_actor()
    from stable_baselines3.common.logger import configure

    model.set_logger(configure(None, []))
    return model, env


def _fill(model, env, n: int) -> np.ndarray:
    """Step the env with the model's (stochastic) actor for n VecEnv steps into the replay buffer."""
    obs = env.reset()
    for _ in range(n):
        action, _ = model.predict(obs, deterministic=False)
        new_obs, rewards, dones, infos = env.step(action)
        model.replay_buffer.add(obs, new_obs, action, rewards, dones, infos)
        obs = new_obs
    return obs


def _flat(module) -> torch.Tensor:
    return torch.cat([p.detach().flatten().clone() for p in module.parameters()])


def test_critic_pretraining_moves_only_the_critic(tmp_path):
    model, env = _model(tmp_path, critic_warmup_gradient_steps=7)
    _fill(model, env, 30)
    for p in model.actor.parameters():  # what WarmStartCallback does for actor_warmup_steps
        p.requires_grad_(False)
    actor, critic, alpha = _flat(model.actor), _flat(model.critic), float(model.log_ent_coef.item())
    model.train(gradient_steps=2, batch_size=32)
    assert model._n_updates == 7  # critic_warmup_gradient_steps, not gradient_steps
    assert torch.equal(_flat(model.actor), actor)
    assert not torch.equal(_flat(model.critic), critic)
    assert float(model.log_ent_coef.item()) == alpha  # no entropy-coefficient step either
    assert model.release_step is None
    for p in model.actor.parameters():
        p.requires_grad_(True)
    model.num_timesteps = 1234
    model.train(gradient_steps=2, batch_size=32)
    assert model.release_step == 1234 and model._n_updates == 9
    assert not torch.equal(_flat(model.actor), actor)


def _distance_to_reference(model, obs: np.ndarray) -> float:
    with torch.no_grad():
        o = torch.as_tensor(obs, dtype=torch.float32)
        return float(((model.actor(o, deterministic=True) - model.reference_actor(o, deterministic=True)) ** 2).mean())


def test_the_bc_term_pulls_the_actor_toward_the_reference(tmp_path):
    results = {}
    for weight in (1e-6, 1e4):
        model, env = _model(tmp_path, seed=3, bc_weight_start=weight, bc_weight_end=weight, actor_lr_scale=1.0)
        _fill(model, env, 30)
        with torch.no_grad():
            model.actor.mu.bias.add_(0.3)  # the actor drifted away from the copy
        obs = model.replay_buffer.observations[:30].reshape(-1, model.replay_buffer.obs_shape[0])
        before = _distance_to_reference(model, obs)
        model.train(gradient_steps=40, batch_size=32)
        results[weight] = _distance_to_reference(model, obs) / before
    assert results[1e4] < 0.5  # pulled back
    assert results[1e4] < 0.5 * results[1e-6]  # and by the BC term, not by SAC's own loss


def test_the_copied_actor_acts_before_learning_starts(tmp_path):
    for start_actions, expect_close in (("policy", True), ("uniform", False)):
        model, env = _model(tmp_path, start_actions=start_actions, log_std_init=-12.0)
        obs = env.reset()
        model._last_obs = obs
        action, _ = model._sample_action(learning_starts=10**6, n_envs=env.num_envs)
        deterministic, _ = model.predict(obs, deterministic=True)
        assert np.allclose(action, deterministic, atol=1e-3) == expect_close


def test_the_reference_actor_survives_save_and_load(tmp_path):
    from pentabot.training.algorithms import algo_class

    model, env = _model(tmp_path)
    with torch.no_grad():
        model.actor.mu.bias.add_(0.1)
    model.save(tmp_path / "m.zip")
    loaded = algo_class("sac").load(tmp_path / "m.zip", env=env, device="cpu")
    assert torch.equal(_flat(loaded.reference_actor), _flat(model.reference_actor))
    assert not torch.equal(_flat(loaded.reference_actor), _flat(loaded.actor))


def test_q_check_compares_with_the_discounted_returns_collected(tmp_path):
    model, env = _model(tmp_path, ent_coef=0.0, gamma=0.9)
    buf = model.replay_buffer
    obs = np.zeros((env.num_envs, buf.obs_shape[0]), np.float32)
    act = np.zeros((env.num_envs, 5), np.float32)
    n = 310
    for i in range(n):
        done = np.full(env.num_envs, i in (99, 199, 299))  # terminals; the last 10 rows end no episode
        buf.add(obs, obs, act, np.ones(env.num_envs, np.float32), done, [{} for _ in range(env.num_envs)])
    check = q_versus_returns(model, window=n)
    assert check is not None
    # the return of r = 1, gamma 0.9, k steps before a terminal: (1 - 0.9^k) / 0.1; the open tail is not scored
    ks = np.array([100 - (i % 100) for i in range(300)])
    assert check.n == 300 * min(4, env.num_envs)
    assert check.return_mean == pytest.approx(float(((1 - 0.9**ks) / 0.1).mean()), rel=1e-5)


def test_the_card_says_how_a_bc_regularized_run_was_made():
    from pentabot.training.model_card import _warm_start

    line = _warm_start(load_hyperparams(HYPERPARAMS_DIR / "sac_3d_robust.yaml", "sac"))
    assert "pentabot3d_robust" in line and "critic-only gradient steps" in line
    assert "behaviour-cloning pull toward the copy" in line and "30 -> 3 over 300000" in line


def test_evaluations_up_to_best_from_steps_are_never_kept_as_best(tmp_path):
    from pentabot.cli import main

    data = yaml.safe_load((HYPERPARAMS_DIR / "sac_3d.yaml").read_text())
    data.update({"n_envs": 4, "checkpoint_every_steps": 400, "net_arch": [16, 16]})
    data["sac"].update({"learning_starts": 100, "batch_size": 16, "buffer_size": 1000, "gradient_steps": 1})
    data["eval"].update({"every_steps": 100, "n_targets": 1, "dwell_s": 0.1, "best_from_steps": 200})
    cfg = tmp_path / "hp.yaml"
    cfg.write_text(yaml.safe_dump(data), encoding="utf-8")
    argv = ["train", "--scenario", "3d", "--config", str(cfg), "--steps-per-phase", "100", "--seed", "1",
            "--runs-dir", str(tmp_path / "runs"), "--name", "b", "--no-progress"]
    assert main(argv) == 0
    run = tmp_path / "runs" / "3d-sac-b"
    rows = (run / "evals.csv").read_text().splitlines()[1:]
    steps_best = [(int(r.split(",")[0]), int(r.split(",")[-1])) for r in rows]
    assert [s for s, _ in steps_best if s <= 200] and all(b == 0 for s, b in steps_best if s <= 200)
    assert [b for s, b in steps_best if s > 200][0] == 1  # the first evaluation after it becomes best
    assert json.loads((run / "best" / "best.json").read_text())["step"] > 200


def test_a_fine_tune_of_the_shipped_sac_run_keeps_its_reference_and_may_keep_any_evaluation(tmp_path):
    from pentabot.training.train import TrainOptions, _load_model, _make_env, _prepare

    p = _prepare(TrainOptions(scenario="3d", from_run="pentabot3d_sac", runs_dir=tmp_path, finetune_steps=100))
    assert p.cfg["eval"]["best_from_steps"] == 0 and p.cfg["actor_warmup_steps"] == 0
    assert p.source is not None
    model = _load_model(p, p.source[0], _make_env(p), p.source[1], tb_dir=tmp_path / "tb")
    assert model.uses_reference and model.release_step is not None  # the BC schedule goes on from the release
    assert not torch.equal(_flat(model.reference_actor), _flat(model.actor))


def test_a_fine_tune_takes_its_step_size_from_its_config_and_acts_with_its_policy(tmp_path, capsys):
    """Editing a copied run's config.yaml (a smaller step size to settle a policy) changes the fine-tune, and
    no uniform random actions drop the held ball first (SB3's learning_starts counts from 0 again)."""
    from pentabot.training.run_archive import open_source
    from pentabot.training.train import TrainOptions, _load_model, _make_env, _prepare

    run, kind = open_source("pentabot3d_sac", tmp_path / "unpacked")
    cfg = yaml.safe_load(run.config_path.read_text())
    assert cfg["sac"]["learning_starts"] > 0
    cfg["sac"]["learning_rate"] = 1.25e-5
    run.config_path.write_text(yaml.safe_dump(cfg))
    p = _prepare(TrainOptions(scenario="3d", from_run=str(run.path / kind), runs_dir=tmp_path, finetune_steps=100))
    assert p.source is not None
    model = _load_model(p, p.source[0], _make_env(p), p.source[1], tb_dir=tmp_path / "tb")
    assert model.lr_schedule(1.0) == pytest.approx(1.25e-5)
    assert model.learning_starts == 0
    assert "kept no replay buffer" in capsys.readouterr().out


def _save_buffer(model, run, num_timesteps: int) -> None:
    n = model.n_envs
    obs = np.zeros((n, *model.observation_space.shape), np.float32)
    model.replay_buffer.add(obs, obs, np.zeros((n, *model.action_space.shape), np.float32), np.ones(n),
                            np.zeros(n), [{}] * n)
    run.model_dir("latest").mkdir(exist_ok=True)
    model.save_replay_buffer(str(run.model_dir("latest") / "replay_buffer.pkl"))
    (run.model_dir("latest") / "state.json").write_text(json.dumps({"num_timesteps": num_timesteps}))


def test_a_fine_tune_keeps_the_replay_buffer_only_if_it_was_rewarded_the_same_way(tmp_path, capsys):
    """The buffer's transitions keep their rewards: it comes along (from latest/: best/ keeps none) only if the
    source's curriculum phase and reward terms over the steps it spans are the fine-tune's."""
    from pentabot.training.run_archive import open_source
    from pentabot.training.train import TrainOptions, _load_model, _make_env, _prepare

    run, kind = open_source("pentabot3d_sac", tmp_path / "unpacked")
    assert kind == "best" and run.meta["phases"] == [[0.05, 10.0]]  # trained in the curriculum's last phase

    def load(scenario: str = "3d"):
        p = _prepare(TrainOptions(scenario=scenario, from_run=str(run.path / kind), runs_dir=tmp_path,
                                  finetune_steps=100))
        assert p.source is not None
        return _load_model(p, p.source[0], _make_env(p), p.source[1], tb_dir=tmp_path / "tb")

    _save_buffer(load(), run, num_timesteps=50_000)
    capsys.readouterr()
    assert load().replay_buffer.size() == 1  # one add: a row per env
    assert "comes along" in capsys.readouterr().out
    # another reward (the time-in-band bonus): left behind
    band = Path(__file__).resolve().parents[1] / "training" / "scenarios" / "3d_band.toml"
    assert load(str(band)).replay_buffer.size() == 0
    assert "rewards other terms" in capsys.readouterr().out
    # a run whose buffer still holds steps of an earlier, wider phase: left behind
    size = yaml.safe_load(run.config_path.read_text())["sac"]["buffer_size"]
    meta = json.loads((run.path / "meta.json").read_text())
    meta.update(phases=[[0.15, 50.0], [0.1, 30.0], [0.05, 10.0]], steps_per_phase=size)
    (run.path / "meta.json").write_text(json.dumps(meta))
    _save_buffer(load(), run, num_timesteps=2 * size + size // 2)  # in phase 3; the buffer reaches into phase 2
    capsys.readouterr()
    assert load().replay_buffer.size() == 0
    assert "(sigma_p, sigma_v) (0.1, 30), (0.05, 10), the fine-tune with (0.05, 10)" in capsys.readouterr().out
    # unless the fine-tune's config says to keep it anyway (or never to)
    cfg = yaml.safe_load(run.config_path.read_text())
    for mode, size in (("always", 1), ("never", 0)):
        run.config_path.write_text(yaml.safe_dump({**cfg, "finetune_replay": mode}))
        assert load().replay_buffer.size() == size
        assert f"finetune_replay {mode}" in capsys.readouterr().out
