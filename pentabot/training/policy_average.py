"""An exponential moving average of the actor's weights (Polyak averaging), evaluated beside the actor itself.

Why: off-policy actors in 3D (CrossQ) jump between evaluations: a model that reaches 20 of 20 targets is 5 of 20
a few thousand updates later. An average of the weights over the last `horizon_steps` env steps sits in the
middle of the region the updates wander in, as stochastic weight averaging does for supervised nets. The
average never acts in training (the data and the updates are those of the actor itself); the training-time
evaluation scores both, and best/ keeps whichever scores better (`best.json` says which).

The average covers the actor's whole state: weights, and the running statistics of CrossQ's batch
renormalization, so the averaged network is evaluated with statistics of the same period. Integer buffers
(step counters) are the actor's own.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch
from stable_baselines3.common.callbacks import BaseCallback

AVERAGE_FILE = "policy_average.pt"
# PPO's actor inside its ActorCriticPolicy (the off-policy algorithms have a separate `actor` module)
_PPO_ACTOR_PREFIXES = ("mlp_extractor.policy_net.", "action_net.", "log_std")


def actor_state(policy: Any) -> dict[str, torch.Tensor]:
    """The actor's entries of `policy.state_dict()` (views, not copies), keyed as there."""
    state = policy.state_dict(keep_vars=False)
    if hasattr(policy, "actor"):
        return {k: v for k, v in state.items() if k.startswith("actor.")}
    return {k: v for k, v in state.items() if k.startswith(_PPO_ACTOR_PREFIXES)}


class PolicyAverage:
    """The running average; `update()` once per vectorized step of `n_envs` env steps."""

    def __init__(self, policy: Any, horizon_steps: int, n_envs: int) -> None:
        if horizon_steps < 1:
            raise ValueError(f"horizon_steps must be >= 1, got {horizon_steps}")
        self.policy = policy
        self.horizon_steps = int(horizon_steps)
        # per vectorized step: the weight of the newest weights, so the average spans ~horizon_steps env steps
        self.rate = min(1.0, float(n_envs) / float(horizon_steps))
        # The actor's live tensors, taken once: the optimizer, batch renormalization and load_state_dict all
        # change them in place, so update() (every vectorized step) need not rebuild the policy's state_dict.
        self._live = actor_state(policy)
        self.average = {k: v.detach().clone() for k, v in self._live.items()}

    @torch.no_grad()
    def update(self) -> None:
        """Move the average toward the actor's current state by `rate`."""
        for k, v in self._live.items():
            avg = self.average[k]
            if avg.is_floating_point():
                avg.lerp_(v, self.rate)
            else:
                avg.copy_(v)

    @contextmanager
    def swapped_in(self) -> Iterator[None]:
        """The averaged weights in the policy for the block (to evaluate or save it), the actor's after."""
        own = {k: v.clone() for k, v in self._live.items()}
        self.policy.load_state_dict(self.average, strict=False)
        try:
            yield
        finally:
            self.policy.load_state_dict(own, strict=False)

    def save(self, folder: Path) -> None:
        """Write the average into a model folder (latest/), for `--resume`."""
        torch.save({"horizon_steps": self.horizon_steps, "average": self.average}, folder / AVERAGE_FILE)

    def load(self, folder: Path) -> bool:
        """Take the average from a model folder if it has one with the same entries; returns whether it did."""
        path = folder / AVERAGE_FILE
        if not path.is_file():
            return False
        saved = torch.load(path, map_location="cpu", weights_only=True)
        average = saved.get("average", {})
        if set(average) != set(self.average) or any(
            tuple(average[k].shape) != tuple(v.shape) for k, v in self.average.items()
        ):
            return False
        self.average = {k: average[k].to(v.dtype) for k, v in self.average.items()}
        return True


class PolicyAverageCallback(BaseCallback):
    """Updates a PolicyAverage after every vectorized env step (each update of the actor falls between two)."""

    def __init__(self, average: PolicyAverage) -> None:
        super().__init__(0)
        self.average = average

    def _on_step(self) -> bool:
        self.average.update()
        return True
