"""SAC-family options (TQC, CrossQ, entropy target, SAC warm start): they validate with named-key errors,
and a few-hundred-step run of each new algorithm trains, evaluates, exports and reloads."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from pentabot.errors import ConfigError
from pentabot.training.hyperparams import HYPERPARAMS_DIR, load_hyperparams, validate_hyperparams


def _base(algo: str) -> dict:
    return yaml.safe_load((HYPERPARAMS_DIR / f"{algo}_3d.yaml").read_text())


@pytest.mark.parametrize("algo", ["tqc", "crossq"])
def test_new_algorithm_files_validate_with_their_own_keys(algo):
    cfg = load_hyperparams(HYPERPARAMS_DIR / f"{algo}_3d.yaml", algo)
    assert cfg[algo]["target_entropy"] == -10.0
    assert ("n_quantiles" in cfg[algo]) == (algo == "tqc")
    assert ("tau" in cfg[algo]) == (algo == "tqc")  # CrossQ has no target network
    assert ("critic_net_arch" in cfg[algo]) == (algo == "crossq")


@pytest.mark.parametrize(
    ("algo", "key", "value", "needle"),
    [
        ("tqc", "n_quantiles", 1, "tqc.n_quantiles"),
        ("tqc", "top_quantiles_to_drop_per_net", 30, "tqc.top_quantiles_to_drop_per_net"),
        ("crossq", "tau", 0.005, "crossq.tau"),
        ("crossq", "critic_net_arch", [0], "crossq.critic_net_arch"),
        ("sac", "target_entropy", "high", "sac.target_entropy"),
    ],
)
def test_bad_new_options_name_the_key(algo, key, value, needle):
    data = _base(algo)
    data[algo][key] = value
    with pytest.raises(ConfigError, match=needle.replace(".", r"\.")):
        validate_hyperparams(data, algo, where="hp.yaml")


def test_crossq_refuses_a_warm_start_and_tables_of_other_algorithms():
    data = _base("crossq")
    data["init_policy"] = "pentabot3d_ppo"
    with pytest.raises(ConfigError, match="init_policy"):
        validate_hyperparams(data, "crossq", where="hp.yaml")
    data = _base("tqc")
    data["sac"] = {}
    with pytest.raises(ConfigError, match="'sac:' table"):
        validate_hyperparams(data, "tqc", where="hp.yaml")


def _tiny(tmp_path: Path, algo: str, extra: dict | None = None) -> Path:
    data = _base(algo)
    data.update({"n_envs": 4, "checkpoint_every_steps": 400, **(extra or {})})
    data[algo].update({"learning_starts": 100, "batch_size": 32, "buffer_size": 2000, "gradient_steps": 1})
    if algo == "crossq":
        data[algo]["critic_net_arch"] = [32, 32]
    data["eval"].update({"every_steps": 400, "n_targets": 1, "dwell_s": 0.3})
    p = tmp_path / f"{algo}.yaml"
    p.write_text(yaml.safe_dump(data), encoding="utf-8")
    return p


@pytest.mark.parametrize("algo", ["tqc", "crossq"])
def test_a_tiny_run_of_each_new_algorithm_trains_exports_and_acts(tmp_path, algo):
    import onnxruntime as ort

    from pentabot.cli import main

    cfg = _tiny(tmp_path, algo)
    argv = ["train", "--scenario", "3d", "--config", str(cfg), "--steps-per-phase", "200", "--seed", "1",
            "--runs-dir", str(tmp_path / "runs"), "--name", "t", "--no-progress"]
    assert main(argv) == 0  # no --algo: the file's algo is used
    run = tmp_path / "runs" / f"3d-{algo}-t"
    summary = json.loads((run / "summary.json").read_text())
    assert summary["total_steps"] >= 600 and summary["env_steps_per_s"] > 0
    assert "time_to_paper_accuracy_s" in summary
    assert (run / "best" / "model.zip").is_file()
    out = tmp_path / f"{algo}.onnx"
    assert main(["export", str(run), "--out", str(out)]) == 0
    sess = ort.InferenceSession(str(out))
    obs = np.zeros((1, sess.get_inputs()[0].shape[1]), np.float32)
    action = np.asarray(sess.run(None, {sess.get_inputs()[0].name: obs})[0])
    assert action.shape == (1, 5) and np.all(np.abs(action) <= 1.0)


def test_sac_warm_start_copies_the_ppo_actor_as_its_pre_tanh_mean(tmp_path):
    import torch

    from pentabot.training.train import TrainOptions, _make_env, _new_model, _prepare
    from pentabot.training.warm_start import actor_from_onnx, resolve_policy

    cfg = _tiny(tmp_path, "sac", {"net_arch": [64, 64], "activation": "tanh", "obs_version": 1})
    p = _prepare(TrainOptions(scenario="3d", algo="sac", config=str(cfg), runs_dir=tmp_path))
    env = _make_env(p)
    model = _new_model(p, env, tmp_path / "tb")
    onnx_path = resolve_policy("pentabot3d_ppo")
    actor_from_onnx(model, onnx_path, log_std_init=-2.5)
    import onnxruntime as ort

    sess = ort.InferenceSession(str(onnx_path))
    obs = env.reset()[:2].astype(np.float32)
    ppo = np.asarray(sess.run(None, {sess.get_inputs()[0].name: obs})[0])
    with torch.no_grad():
        mean, log_std, _ = model.policy.actor.get_action_dist_params(torch.as_tensor(obs))
    # the PPO mean is clipped to [-1, 1]; the SAC actor's mu before tanh is that same mean where it is inside
    inside = np.abs(ppo) < 0.999
    assert inside.any()
    np.testing.assert_allclose(mean.numpy()[inside], ppo[inside], atol=1e-4)
    np.testing.assert_allclose(log_std.numpy(), -2.5, atol=1e-6)


def test_a_wall_budget_ends_the_run_with_its_summary_and_the_curriculum_can_start_late(tmp_path):
    from pentabot.cli import main

    cfg = _tiny(tmp_path, "sac", {"curriculum_from_phase": 3})
    argv = ["train", "--scenario", "3d", "--config", str(cfg), "--steps-per-phase", "1000000", "--seed", "1",
            "--runs-dir", str(tmp_path / "runs"), "--name", "w", "--no-progress", "--max-wall-min", "0.05"]
    assert main(argv) == 0
    run = tmp_path / "runs" / "3d-sac-w"
    summary = json.loads((run / "summary.json").read_text())
    meta = json.loads((run / "meta.json").read_text())
    assert 0 < summary["total_steps"] < 1_000_000 and meta["total_steps"] == 1_000_000
    assert meta["phases"] == [[0.05, 10.0]]  # the paper's last phase only
    assert (run / "final" / "model.zip").is_file()
    assert "--max-wall-min 0.05" in (run / "command.txt").read_text()


def test_actor_lr_scale_shrinks_only_the_actors_steps(tmp_path):
    from pentabot.training.train import TrainOptions, _make_env, _new_model, _prepare

    steps = {}
    for scale in (1.0, 0.01):
        cfg = _tiny(tmp_path, "sac")
        data = yaml.safe_load(cfg.read_text())
        data["sac"]["actor_lr_scale"] = scale
        cfg.write_text(yaml.safe_dump(data), encoding="utf-8")
        p = _prepare(TrainOptions(scenario="3d", algo="sac", config=str(cfg), runs_dir=tmp_path, seed=2))
        model = _new_model(p, _make_env(p), tmp_path / "tb")
        out = []
        for net, opt in ((model.actor.mu, model.actor.optimizer), (model.critic.qf0[0], model.critic.optimizer)):
            before = net.weight.detach().clone()
            opt.zero_grad()
            net.weight.sum().backward()
            opt.step()
            out.append(float((net.weight.detach() - before).abs().max()))
            assert opt.param_groups[0]["lr"] == pytest.approx(data["sac"]["learning_rate"])  # restored after the step
        steps[scale] = out
    assert steps[0.01][0] == pytest.approx(0.01 * steps[1.0][0], rel=1e-3)  # Adam's first step is lr-sized
    assert steps[0.01][1] == pytest.approx(steps[1.0][1], rel=1e-6)
