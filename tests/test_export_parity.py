"""ONNX export: the graph reproduces SB3's deterministic action (normalization and scaling inside) within 1e-5
(CrossQ's batch renormalization: within the export gate, a tenth of a PWM count)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from pentabot.errors import UsageError
from pentabot.training.export import (
    INPUT_NAME,
    OUTPUT_NAME,
    PARITY_TOL,
    REQUIRED_METADATA,
    export_graph,
    max_parity_error,
    read_metadata,
)
from pentabot.training.policy_graph import build_policy_graph

META = {
    "pentabot.scenario": "2d",
    "pentabot.obs_layout_version": "1",
    "pentabot.control_period_s": "0.01",
    "pentabot.remap": "1",
    "pentabot.n_coils": "1",
    "pentabot.algo": "test",
}


def _env() -> VecNormalize:
    # Pendulum with its torque rescaled to [-1, 1], like the rig's duties.
    def make() -> gym.Env:
        one = np.ones(1, dtype=np.float32)
        return gym.wrappers.RescaleAction(gym.make("Pendulum-v1"), -one, one)

    env = VecNormalize(DummyVecEnv([make, make]), norm_obs=True, norm_reward=False)
    env.seed(0)
    return env


@pytest.fixture(scope="module")
def models() -> dict[str, tuple[object, VecNormalize]]:
    torch.manual_seed(0)
    out = {}
    env = _env()
    ppo = PPO(
        "MlpPolicy",
        env,
        n_steps=64,
        batch_size=64,
        n_epochs=2,
        seed=0,
        device="cpu",
        policy_kwargs={"log_std_init": 0.5},
    )
    ppo.learn(256)
    # SB3 initializes the action head with gain 0.01; widen it so the outputs span the range and reach the clip.
    with torch.no_grad():
        action_net = ppo.policy.action_net
        assert isinstance(action_net, torch.nn.Linear)
        action_net.weight.mul_(200.0)
    out["ppo"] = (ppo, env)
    env2 = _env()
    sac = SAC(
        "MlpPolicy", env2, learning_starts=32, batch_size=32, seed=0, device="cpu", policy_kwargs={"net_arch": [32, 32]}
    )
    sac.learn(200)
    out["sac"] = (sac, env2)
    from sb3_contrib import CrossQ

    env3 = _env()
    crossq = CrossQ("MlpPolicy", env3, learning_starts=32, batch_size=32, seed=0, device="cpu",
                    policy_kwargs={"net_arch": {"pi": [32, 32], "qf": [64, 64]}})
    crossq.learn(300)
    out["crossq"] = (crossq, env3)
    return out


def _observations(n: int, seed: int = 1) -> np.ndarray:
    # Raw Pendulum observations (cos, sin, angular velocity), including values past the normalizer's clip.
    rng = np.random.default_rng(seed)
    th = rng.uniform(-np.pi, np.pi, n)
    w = rng.uniform(-12.0, 12.0, n)
    return np.stack([np.cos(th), np.sin(th), w], axis=1).astype(np.float32)


@pytest.mark.parametrize("algo", ["ppo", "sac", "crossq"])
def test_onnx_matches_sb3_deterministic_action(models, algo, tmp_path):
    model, env = models[algo]
    graph = build_policy_graph(model, env)
    path = export_graph(graph, 3, tmp_path / f"{algo}.onnx", META)
    obs = _observations(10_000)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = np.asarray(sess.run([OUTPUT_NAME], {INPUT_NAME: obs})[0])
    want, _ = model.predict(env.normalize_obs(obs), deterministic=True)
    assert got.dtype == np.float32 and got.shape == (10_000, 1)
    tol = PARITY_TOL if algo == "crossq" else 1e-5
    assert np.max(np.abs(got - want)) <= tol
    assert max_parity_error(graph, path, obs) <= tol  # what `pentabot export` gates on
    # The policy is not constant: parity over a varied output range means something.
    assert np.ptp(got) > 0.05
    assert np.all(np.abs(got) <= 1.0)
    # No node that computes nothing (onnx_lean): the host pays per kernel, every control period.
    ops = [n.op_type for n in onnx.load(str(path)).graph.node]
    assert "Flatten" not in ops and "Min" not in ops and "Max" not in ops
    # Dynamic batch: a single observation works too.
    one = np.asarray(sess.run([OUTPUT_NAME], {INPUT_NAME: obs[:1]})[0])
    assert np.max(np.abs(one - want[:1])) <= tol


def test_normalization_is_inside_the_graph(models, tmp_path):
    model, env = models["ppo"]
    path = export_graph(build_policy_graph(model, env), 3, tmp_path / "p.onnx", META)
    obs = _observations(2000, seed=3)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    (raw,) = sess.run([OUTPUT_NAME], {INPUT_NAME: obs})
    unnormalized, _ = model.predict(obs, deterministic=True)
    # Feeding raw observations to the bare SB3 policy gives other actions: the graph must normalize.
    assert np.max(np.abs(raw - unnormalized)) > 1e-3


def test_metadata_is_attached_and_required(models, tmp_path):
    model, env = models["sac"]
    path = export_graph(build_policy_graph(model, env), 3, tmp_path / "s.onnx", META)
    meta = read_metadata(path)
    for key in REQUIRED_METADATA:
        assert meta[key] == META[key]
    incomplete = {k: v for k, v in META.items() if k != "pentabot.remap"}
    with pytest.raises(UsageError, match="pentabot.remap"):
        export_graph(build_policy_graph(model, env), 3, tmp_path / "t.onnx", incomplete)
    with pytest.raises(UsageError, match=".onnx"):
        export_graph(build_policy_graph(model, env), 3, tmp_path / "t.pt", META)
