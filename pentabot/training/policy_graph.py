"""The deployable policy as one torch module: raw observation -> normalized -> actor -> scaled, clipped coil drives.

This is the one definition of "what the policy computes at deployment": the ONNX export traces
it, and the training-time bench evaluation runs it in torch, so the model chosen as best is
scored on exactly the function that ships.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from torch import nn

from pentabot.errors import UsageError


class PolicyGraph(nn.Module):
    """Deterministic SB3 actor with observation normalization and action scaling inside.

    forward(obs float32 [batch, obs_dim]) -> action float32 [batch, n_actions] in [-1, 1].
    """

    # buffers (register_buffer): saved with the graph and exported as ONNX constants
    obs_mean: torch.Tensor
    obs_inv_std: torch.Tensor
    action_low: torch.Tensor
    action_high: torch.Tensor

    def __init__(
        self,
        actor: nn.Module,
        squash: bool,
        action_low: np.ndarray,
        action_high: np.ndarray,
        obs_mean: np.ndarray | None,
        obs_var: np.ndarray | None,
        clip_obs: float,
        epsilon: float,
    ) -> None:
        super().__init__()
        self.actor = actor
        self.squash = bool(squash)
        self.normalize = obs_mean is not None
        obs_dim = None if obs_mean is None else int(np.asarray(obs_mean).size)
        if self.normalize:
            # Stored as buffers so they are constants of the traced graph.
            self.register_buffer("obs_mean", torch.as_tensor(np.asarray(obs_mean, dtype=np.float32)))
            self.register_buffer(
                "obs_inv_std",
                torch.as_tensor((1.0 / np.sqrt(np.asarray(obs_var, dtype=np.float64) + epsilon)).astype(np.float32)),
            )
        self.clip_obs = float(clip_obs)
        self.obs_dim = obs_dim
        self.register_buffer("action_low", torch.as_tensor(np.asarray(action_low, dtype=np.float32)))
        self.register_buffer("action_high", torch.as_tensor(np.asarray(action_high, dtype=np.float32)))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = obs
        if self.normalize:
            x = torch.clamp((x - self.obs_mean) * self.obs_inv_std, -self.clip_obs, self.clip_obs)
        mean = self.actor(x)
        if self.squash:
            # SAC: tanh-squashed mean in [-1, 1], rescaled to the action space.
            a = torch.tanh(mean)
            a = self.action_low + 0.5 * (a + 1.0) * (self.action_high - self.action_low)
        else:
            # PPO: the Gaussian mean, clipped to the action space as SB3's predict does.
            a = torch.maximum(torch.minimum(mean, self.action_high), self.action_low)
        return torch.clamp(a, -1.0, 1.0)


class _PpoActor(nn.Module):
    """Deterministic PPO actor: features -> mlp_extractor.actor -> action_net (the Gaussian mean)."""

    def __init__(self, policy: Any) -> None:
        super().__init__()
        self.features = policy.pi_features_extractor
        self.latent = policy.mlp_extractor.policy_net
        self.action_net = policy.action_net

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.action_net(self.latent(self.features(obs)))


class _SacActor(nn.Module):
    """Deterministic SAC/TQC/CrossQ actor: features -> latent_pi -> mu (pre-tanh mean)."""

    def __init__(self, policy: Any) -> None:
        super().__init__()
        actor = policy.actor
        self.features = actor.features_extractor
        self.latent = actor.latent_pi
        self.mu = actor.mu

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.mu(self.latent(self.features(obs)))


def build_policy_graph(model: Any, vecnormalize: Any | None = None) -> PolicyGraph:
    """Wrap a trained SB3 PPO or SAC-family (SAC, TQC, CrossQ) model (and its VecNormalize, if any) as a
    PolicyGraph on CPU (eval mode: CrossQ's batch renormalization uses its running statistics)."""
    from stable_baselines3 import PPO

    from pentabot.training.algorithms import has_squashed_actor

    if isinstance(model, PPO):
        if getattr(model.policy, "use_sde", False):
            raise UsageError("export of gSDE PPO policies is not supported; train with use_sde: false")
        actor: nn.Module = _PpoActor(model.policy)
        squash = False
    elif has_squashed_actor(model):
        actor = _SacActor(model.policy)
        squash = True
    else:
        raise UsageError(
            f"cannot export a {type(model).__name__} model: only PPO and SAC-family (SAC, TQC, CrossQ) are supported"
        )
    space = model.action_space
    if not isinstance(space, gym.spaces.Box):
        raise UsageError(f"only a continuous (Box) action space can be exported, got {space}")
    mean = var = None
    clip_obs, eps = 10.0, 1e-8
    if vecnormalize is not None and getattr(vecnormalize, "norm_obs", False):
        mean, var = vecnormalize.obs_rms.mean, vecnormalize.obs_rms.var
        clip_obs, eps = float(vecnormalize.clip_obs), float(vecnormalize.epsilon)
    import copy

    graph = PolicyGraph(copy.deepcopy(actor).cpu(), squash, space.low, space.high, mean, var, clip_obs, eps)
    graph.eval()
    return graph
