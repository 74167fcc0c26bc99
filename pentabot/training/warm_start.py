"""Warm starts for PPO, SAC and TQC: the actor of a new run taken from an exported PPO policy, then the
critic trained alone for a while, and domain randomization widened gradually.

Why: on 2 shared cores a robust run from scratch spends millions of steps relearning to hold the
ball at all. A shipped nominal policy already holds it; its actor (same layer widths) is copied
in, with zero weights on the observation entries it never had (a version-1 policy on the
version-2 observation acts exactly as before). PPO's advantages come from the critic, which
starts random: for `actor_warmup_steps` the actor (and its log std) is frozen so the critic
learns the warm-started policy's values first. SAC and TQC get the same hidden layers and the PPO mean
layer as their pre-tanh mean `mu` (tanh(m) ~ clip(m) for the small drives a hold needs; the first
evaluation shows how close), with the state-dependent log std set to the config's log_std_init.
`domain_ramp_steps` scales every domain range
from 0 to its full width over that many steps (pentabot.sim.domain.DomainRandomizer.scale).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from pentabot.errors import UsageError

# exported PolicyGraph parameter -> SB3 ActorCriticPolicy parameter
_ONNX_TO_SB3 = {
    "actor.latent.{i}.weight": "mlp_extractor.policy_net.{i}.weight",
    "actor.latent.{i}.bias": "mlp_extractor.policy_net.{i}.bias",
}


def resolve_policy(path_or_name: str) -> Path:
    """An .onnx path, or the name of a shipped policy."""
    from pentabot.policies import find_shipped

    p = Path(path_or_name)
    if p.is_file():
        return p
    shipped = find_shipped(path_or_name)
    if shipped is None:
        raise UsageError(f"init_policy {path_or_name!r}: no such file or shipped policy")
    return shipped


def actor_from_onnx(model: Any, onnx_path: str | Path, log_std_init: float = -3.0) -> list[str]:
    """Copy an exported PPO policy's actor into `model` (SB3 PPO, SAC or TQC, same hidden widths); returns the
    names set. `log_std_init`: the SAC/TQC actor's log std after the copy (its log-std layer: zero weights).

    Observation columns the exported policy lacks (a newer layout appends them) get zero weights."""
    import onnx
    import torch
    from onnx import numpy_helper

    graph = onnx.load(str(onnx_path)).graph
    weights = {i.name: numpy_helper.to_array(i) for i in graph.initializer}
    state = model.policy.state_dict()
    squashed = "actor.mu.weight" in state  # SAC / TQC
    latent = "actor.latent_pi.{i}.{kind}" if squashed else "mlp_extractor.policy_net.{i}.{kind}"
    first = latent.format(i=0, kind="weight")
    mapping: dict[str, str] = {
        "actor.action_net.weight": "actor.mu.weight" if squashed else "action_net.weight",
        "actor.action_net.bias": "actor.mu.bias" if squashed else "action_net.bias",
    }
    for name in weights:
        if name.startswith("actor.latent."):
            i, kind = name.split(".")[2], name.split(".")[3]
            mapping[name] = latent.format(i=i, kind=kind)
    missing = [k for k in mapping.values() if k not in state]
    if missing or "actor.action_net.weight" not in weights:
        raise UsageError(
            f"{onnx_path}: not a PPO policy export with this network's layers ({missing or 'no action_net'})"
        )
    done = []
    for src, dst in mapping.items():
        value = weights[src]
        target = state[dst]
        if dst == first and value.shape[1] < target.shape[1]:
            value = np.concatenate(
                [value, np.zeros((value.shape[0], target.shape[1] - value.shape[1]), value.dtype)], 1
            )
        if tuple(value.shape) != tuple(target.shape):
            raise UsageError(
                f"{onnx_path}: layer {src} has shape {value.shape}, the new network's {dst} has {tuple(target.shape)}: "
                "use the same net_arch as the policy"
            )
        state[dst] = torch.as_tensor(np.array(value), dtype=target.dtype)
        done.append(dst)
    if squashed and "actor.log_std.weight" in state:
        # A state-independent, small exploration noise to start from: the copied policy already holds the ball.
        state["actor.log_std.weight"] = torch.zeros_like(state["actor.log_std.weight"])
        state["actor.log_std.bias"] = torch.full_like(state["actor.log_std.bias"], float(log_std_init))
        done += ["actor.log_std.weight", "actor.log_std.bias"]
    model.policy.load_state_dict(state)
    return done


def _actor_parameters(policy: Any) -> list[Any]:
    if hasattr(policy, "actor"):  # SAC / TQC: the whole actor (mean and log std layers)
        return list(policy.actor.parameters())
    params = list(policy.mlp_extractor.policy_net.parameters()) + list(policy.action_net.parameters())
    if hasattr(policy, "log_std"):
        params.append(policy.log_std)
    return params


def _actor_norm_layers(policy: Any) -> list[Any]:
    """The actor's normalization layers with running statistics (CrossQ's batch renormalization)."""
    actor = getattr(policy, "actor", None)
    if actor is None:
        return []
    return [m for m in actor.modules() if hasattr(m, "momentum") and (hasattr(m, "ra_mean") or
                                                                      hasattr(m, "running_mean"))]


class WarmStartCallback(BaseCallback):
    """Freezes the actor for the first `actor_warmup_steps` and ramps the domain ranges over `ramp_steps`.

    Frozen means the policy acts exactly as it did: its weights, and (CrossQ) the running statistics of
    its batch renormalization, which CrossQ's updates move in training mode even with no gradient; a
    fresh buffer's narrow data would otherwise renormalize a frozen actor into another policy."""

    def __init__(self, actor_warmup_steps: int = 0, ramp_steps: int = 0, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.actor_warmup_steps = int(actor_warmup_steps)
        self.ramp_steps = int(ramp_steps)
        self._frozen: bool | None = None
        self._momentum: list[float] = []

    def _apply(self) -> None:
        from pentabot.training.curriculum import base_env

        frozen = self.num_timesteps < self.actor_warmup_steps
        if self.actor_warmup_steps > 0 and frozen != self._frozen:
            for p in _actor_parameters(self.model.policy):
                p.requires_grad_(not frozen)
            norms = _actor_norm_layers(self.model.policy)
            if frozen:
                self._momentum = [float(m.momentum) for m in norms]
                for m in norms:
                    m.momentum = 0.0
            elif self._momentum:
                for m, momentum in zip(norms, self._momentum, strict=True):
                    m.momentum = momentum
            self._frozen = frozen
        sim = base_env(self.training_env).sim  # type: ignore[attr-defined]
        if sim.domain is not None and self.ramp_steps > 0:
            sim.domain.scale = min(1.0, self.num_timesteps / self.ramp_steps)
            self.logger.record("domain/scale", sim.domain.scale)

    def _on_training_start(self) -> None:
        self._apply()

    def _on_rollout_start(self) -> None:
        self._apply()

    def _on_step(self) -> bool:
        return True
