"""Warm starts: a shipped policy's actor copied into a new PPO network (acting exactly as the
export on the observation entries it knew), the actor frozen while the critic warms up, and the
domain ranges widened from zero."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pentabot.errors import UsageError
from pentabot.model.observation import observation_dim
from pentabot.model.scenario import load_scenario
from pentabot.sim.vec_env import PentabotVecEnv
from pentabot.training.warm_start import WarmStartCallback, actor_from_onnx, resolve_policy


def _ppo(env, arch=(64, 64)):
    from stable_baselines3 import PPO

    kw = {"net_arch": {"pi": list(arch), "vf": list(arch)}, "activation_fn": torch.nn.Tanh}
    return PPO("MlpPolicy", env, policy_kwargs=kw, n_steps=16, batch_size=64, device="cpu")


def test_the_copied_actor_acts_as_the_exported_policy():
    import onnxruntime as ort

    env = PentabotVecEnv("2d", 4, seed=0, obs_version=2)
    model = _ppo(env)
    path = resolve_policy("pentabot2d_ppo")
    actor_from_onnx(model, path)
    obs = np.random.default_rng(0).normal(size=(200, observation_dim(load_scenario("2d"), 2))).astype(np.float32)
    got, _ = model.predict(obs, deterministic=True)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    (want,) = sess.run(["action"], {"obs": obs[:, :23]})  # the version-1 entries; the new ones weigh 0
    np.testing.assert_allclose(np.asarray(got), np.asarray(want), atol=1e-5)
    with pytest.raises(UsageError, match="same net_arch"):
        actor_from_onnx(_ppo(env, (32, 32)), path)
    with pytest.raises(UsageError, match="no such file or shipped policy"):
        resolve_policy("no_such_policy")


def test_the_actor_is_frozen_during_the_warm_up_and_the_domain_widens():
    env = PentabotVecEnv("2d", 4, seed=0, obs_version=2, domain={"k_range": 0.2})
    model = _ppo(env)
    actor0 = [p.detach().clone() for p in model.policy.action_net.parameters()]
    critic0 = [p.detach().clone() for p in model.policy.value_net.parameters()]
    cb = WarmStartCallback(actor_warmup_steps=10_000, ramp_steps=1_000)
    model.learn(total_timesteps=128, callback=cb)
    assert all(torch.equal(a, p) for a, p in zip(actor0, model.policy.action_net.parameters(), strict=True))
    assert not all(torch.equal(c, p) for c, p in zip(critic0, model.policy.value_net.parameters(), strict=True))
    domain = env.sim.domain
    assert domain is not None
    assert 0.0 < domain.scale < 1.0  # ramped by the steps so far
    k_rel = np.asarray(env.sim.physics._kernel.k) / env.scenario.k
    domain.scale = 0.0
    env.sim.reset()
    np.testing.assert_allclose(np.asarray(env.sim.physics._kernel.k), env.scenario.k)  # scale 0: the nominal plant
    assert np.ptp(k_rel) > 0
    model.num_timesteps = 20_000  # past the warm-up: the actor learns again
    model.learn(total_timesteps=128, callback=cb, reset_num_timesteps=False)
    assert not all(torch.equal(a, p) for a, p in zip(actor0, model.policy.action_net.parameters(), strict=True))
    assert domain.scale == 1.0


def test_a_frozen_crossq_actor_acts_exactly_as_before_batch_renormalization_included():
    """CrossQ's updates run the actor's batch renormalization in training mode, which moves its running
    statistics even with no gradient: frozen must keep those too, or the warm-up changes the policy."""
    from sb3_contrib import CrossQ

    env = PentabotVecEnv("2d", 4, seed=0, obs_version=2)
    model = CrossQ("MlpPolicy", env, learning_starts=0, batch_size=64, policy_delay=1, seed=0, device="cpu",
                   policy_kwargs={"net_arch": {"pi": [32, 32], "qf": [64, 64]}})
    n_obs = int(np.prod(env.observation_space.shape or (0,)))
    obs = np.random.default_rng(0).normal(0.0, 1.0, (64, n_obs)).astype(np.float32)

    def act() -> np.ndarray:
        return model.predict(obs, deterministic=True)[0]

    before = act()
    cb = WarmStartCallback(actor_warmup_steps=10_000)
    model.learn(total_timesteps=200, callback=cb)
    np.testing.assert_array_equal(act(), before)
    model.num_timesteps = 20_000  # released: it learns, statistics and all
    model.learn(total_timesteps=200, callback=cb, reset_num_timesteps=False)
    assert np.max(np.abs(act() - before)) > 1e-4
