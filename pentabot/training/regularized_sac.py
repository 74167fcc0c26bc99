"""SAC with a critic pre-training phase and a behaviour-cloning pull toward a reference actor (TD3+BC-style).

Why: a SAC actor warm-started from a working PPO policy collapses as soon as it trains against a critic
that has not converged (docs/experiments/sac3d.md): the critic's action gradient is noise, and Adam follows
its sign. So, with `init_policy` set:

* while the actor is frozen (`actor_warmup_steps`, pentabot.training.warm_start.WarmStartCallback) only the
  critics learn, `critic_warmup_gradient_steps` gradient steps per update (a high update-to-data ratio),
  from data the copied actor collects with its own small noise (`start_actions: policy`, not SB3's uniform
  random actions before `learning_starts`, which drop the ball and fill the buffer with falls);
* once released, the actor's loss is SAC's divided by the batch's mean |Q| (TD3+BC's normalization, so the
  weight below does not depend on the reward scale) plus `bc_weight` times the mean squared difference
  between its deterministic action and the reference actor's (the copy, kept frozen); `bc_weight` goes from
  `bc_weight_start` to `bc_weight_end` over `bc_decay_steps` env steps after the release (geometrically,
  linearly when the end is 0).

With `bc_weight_start` 0 and no critic warm-up gradient steps this is SB3's SAC unchanged (its own train()).
`q_versus_returns` is the diagnostic that says whether the critic has converged: the critics' Q(s, a) on
recent replay transitions next to the soft discounted returns actually collected from them.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3 import SAC
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import polyak_update

# Replay transitions whose discounted-return tail beyond the window is below this fraction are scored.
_RETURN_TAIL = 0.01


def bc_weight_at(steps_since_release: int, start: float, end: float, decay_steps: int) -> float:
    """The behaviour-cloning weight `steps_since_release` env steps after the actor was released."""
    if start <= 0.0:
        return 0.0
    if decay_steps <= 0 or steps_since_release >= decay_steps:
        return float(end)
    frac = max(steps_since_release, 0) / decay_steps
    if end > 0.0:
        return float(start * (end / start) ** frac)
    return float(start * (1.0 - frac))


class RegularizedSAC(SAC):
    """SB3 SAC plus critic-only updates while the actor is frozen and a decaying BC term toward a reference actor."""

    def __init__(
        self,
        *args: Any,
        bc_weight_start: float = 0.0,
        bc_weight_end: float = 0.0,
        bc_decay_steps: int = 0,
        critic_warmup_gradient_steps: int = 0,
        start_actions: str = "uniform",
        **kwargs: Any,
    ) -> None:
        self.bc_weight_start = float(bc_weight_start)
        self.bc_weight_end = float(bc_weight_end)
        self.bc_decay_steps = int(bc_decay_steps)
        self.critic_warmup_gradient_steps = int(critic_warmup_gradient_steps)
        self.start_actions = str(start_actions)
        self.release_step: int | None = None  # env step of the first actor update (saved with the model)
        self.reference_actor: Any = None
        super().__init__(*args, **kwargs)

    @property
    def uses_reference(self) -> bool:
        return self.bc_weight_start > 0.0

    def _setup_model(self) -> None:
        super()._setup_model()
        if self.uses_reference:
            self.reference_actor = copy.deepcopy(self.actor)
            self.reference_actor.requires_grad_(False)
            self.reference_actor.set_training_mode(False)

    def set_reference_from_actor(self) -> None:
        """Make the reference the actor as it is now (call right after the warm start copied it in)."""
        if self.reference_actor is not None:
            self.reference_actor.load_state_dict(self.actor.state_dict())

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, tensors = super()._get_torch_save_params()
        if self.uses_reference:
            state_dicts = [*state_dicts, "reference_actor"]
        return state_dicts, tensors

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "reference_actor"]

    def _sample_action(self, learning_starts: int, action_noise: Any = None, n_envs: int = 1) -> Any:
        # start_actions "policy": the (warm-started) actor acts from the first step, the updates still wait.
        return super()._sample_action(0 if self.start_actions == "policy" else learning_starts, action_noise, n_envs)

    def actor_frozen(self) -> bool:
        return not any(p.requires_grad for p in self.actor.parameters())

    def bc_weight(self) -> float:
        if self.release_step is None:
            return self.bc_weight_start
        return bc_weight_at(
            self.num_timesteps - self.release_step, self.bc_weight_start, self.bc_weight_end, self.bc_decay_steps
        )

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        frozen = self.actor_frozen()
        if frozen and self.critic_warmup_gradient_steps > 0:
            self._train_critic_only(self.critic_warmup_gradient_steps, batch_size)
            return
        if not self.uses_reference:
            super().train(gradient_steps, batch_size)
            return
        if frozen:
            self._train_critic_only(gradient_steps, batch_size)
            return
        if self.release_step is None:
            self.release_step = int(self.num_timesteps)
        self._train_regularized(gradient_steps, batch_size)

    def _ent_coef(self) -> th.Tensor:
        if self.log_ent_coef is not None:
            return th.exp(self.log_ent_coef.detach())
        return self.ent_coef_tensor

    def _critic_step(self, data: Any, ent_coef: th.Tensor) -> float:
        discounts = data.discounts if data.discounts is not None else self.gamma
        with th.no_grad():
            next_actions, next_log_prob = self.actor.action_log_prob(data.next_observations)
            next_q = th.cat(self.critic_target(data.next_observations, next_actions), dim=1)
            next_q, _ = th.min(next_q, dim=1, keepdim=True)
            next_q = next_q - ent_coef * next_log_prob.reshape(-1, 1)
            target_q = data.rewards + (1 - data.dones) * discounts * next_q
        current_q = self.critic(data.observations, data.actions)
        loss = 0.5 * sum(F.mse_loss(q, target_q) for q in current_q)
        assert isinstance(loss, th.Tensor)
        self.critic.optimizer.zero_grad()
        loss.backward()
        self.critic.optimizer.step()
        return float(loss.item())

    def _train_critic_only(self, gradient_steps: int, batch_size: int) -> None:
        """Critic updates against the frozen actor: no actor step, no entropy-coefficient step."""
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.critic.optimizer])
        ent_coef = self._ent_coef()
        losses = []
        for step in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            losses.append(self._critic_step(data, ent_coef))
            if step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/critic_loss", float(np.mean(losses)))
        self.logger.record("train/ent_coef", float(ent_coef.item()))

    def _train_regularized(self, gradient_steps: int, batch_size: int) -> None:
        """SAC's update with the actor loss normalized by mean |Q| plus the BC pull toward the reference actor."""
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        weight = self.bc_weight()
        ent_coefs, actor_losses, critic_losses, bc_losses = [], [], [], []
        for step in range(gradient_steps):
            data = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)  # type: ignore[union-attr]
            mean_actions, log_std, kwargs = self.actor.get_action_dist_params(data.observations)
            actions_pi, log_prob = self.actor.action_dist.log_prob_from_params(mean_actions, log_std, **kwargs)
            log_prob = log_prob.reshape(-1, 1)
            if self.ent_coef_optimizer is not None and self.log_ent_coef is not None:
                assert isinstance(self.target_entropy, float)
                ent_loss = -(self.log_ent_coef * (log_prob + self.target_entropy).detach()).mean()
                self.ent_coef_optimizer.zero_grad()
                ent_loss.backward()
                self.ent_coef_optimizer.step()
            ent_coef = self._ent_coef()
            ent_coefs.append(float(ent_coef.item()))
            critic_losses.append(self._critic_step(data, ent_coef))

            q_pi = th.cat(self.critic(data.observations, actions_pi), dim=1)
            min_q_pi, _ = th.min(q_pi, dim=1, keepdim=True)
            q_scale = min_q_pi.abs().mean().detach().clamp(min=1e-6)
            sac_loss = (ent_coef * log_prob - min_q_pi).mean() / q_scale
            with th.no_grad():
                ref_actions = self.reference_actor(data.observations, deterministic=True)
            bc_loss = F.mse_loss(th.tanh(mean_actions), ref_actions)
            actor_loss = sac_loss + weight * bc_loss
            actor_losses.append(float(actor_loss.item()))
            bc_losses.append(float(bc_loss.item()))
            self.actor.optimizer.zero_grad()
            actor_loss.backward()
            self.actor.optimizer.step()
            if step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/ent_coef", float(np.mean(ent_coefs)))
        self.logger.record("train/actor_loss", float(np.mean(actor_losses)))
        self.logger.record("train/critic_loss", float(np.mean(critic_losses)))
        self.logger.record("train/bc_loss", float(np.mean(bc_losses)))
        self.logger.record("train/bc_weight", weight)


@dataclass
class QCheck:
    """Critic Q(s, a) next to the soft discounted returns collected from the same replay transitions."""

    n: int
    q_mean: float
    return_mean: float
    rms_error: float
    correlation: float
    critic_spread: float  # mean |Q1 - Q2|: the min over the two critics biases the target down by about this

    def line(self) -> str:
        return (
            f"Q {self.q_mean:.3f} vs discounted return {self.return_mean:.3f} (rms diff {self.rms_error:.3f}, "
            f"corr {self.correlation:.2f}, |Q1-Q2| {self.critic_spread:.3f}, {self.n} transitions)"
        )


def q_versus_returns(model: Any, window: int = 3000, max_envs: int = 4) -> QCheck | None:
    """Compare the critics' min Q(s, a) with the soft discounted return G actually collected after (s, a).

    G_t = r_t + gamma (1 - terminal_t) (G_{t+1} - alpha log pi(a'_{t+1} | s'_{t+1})), over the last `window`
    transitions of the first `max_envs` envs in the replay buffer; only transitions whose return is known to
    within `_RETURN_TAIL` of its value (enough later steps in the window, no time-limit cut in between) are
    scored. None while there are too few. A converged critic of the behaviour policy has Q ~ G."""
    buf = model.replay_buffer
    gamma = float(model.gamma)
    margin = int(math.ceil(math.log(_RETURN_TAIL) / math.log(gamma))) if 0 < gamma < 1 else 1
    size = buf.buffer_size if buf.full else buf.pos
    n_rows = min(window, size)
    if n_rows <= margin + 1:
        return None
    rows = (np.arange(buf.pos - n_rows, buf.pos)) % buf.buffer_size
    envs = list(range(min(max_envs, buf.n_envs)))
    obs = buf.observations[rows][:, envs]
    next_obs = buf.next_observations[rows][:, envs] if not buf.optimize_memory_usage else None
    if next_obs is None:
        return None
    actions = buf.actions[rows][:, envs]
    rewards = buf.rewards[rows][:, envs]
    dones = buf.dones[rows][:, envs]
    timeouts = buf.timeouts[rows][:, envs] if buf.handle_timeout_termination else np.zeros_like(dones)
    alpha = float(th.exp(model.log_ent_coef.detach()).item()) if model.log_ent_coef is not None else float(
        model.ent_coef_tensor.item()
    )
    t, e = rewards.shape
    with th.no_grad():
        flat_next = th.as_tensor(next_obs.reshape(t * e, -1), dtype=th.float32)
        _, next_log_prob = model.actor.action_log_prob(flat_next)
        next_log_prob = next_log_prob.numpy().reshape(t, e)
        q = th.cat(
            model.critic(
                th.as_tensor(obs.reshape(t * e, -1), dtype=th.float32),
                th.as_tensor(actions.reshape(t * e, -1), dtype=th.float32),
            ),
            dim=1,
        )
        q_min = q.min(dim=1).values.numpy().reshape(t, e)
        spread = (q.max(dim=1).values - q.min(dim=1).values).numpy().reshape(t, e)
    returns = np.zeros((t, e))
    known = np.zeros((t, e), dtype=np.int64)  # later steps the return at t is built from (same episode)
    g = np.zeros(e)
    k = np.zeros(e, dtype=np.int64)
    for i in range(t - 1, -1, -1):
        terminal = dones[i] * (1 - timeouts[i])
        cut = timeouts[i] > 0
        g = rewards[i] + gamma * (1 - terminal) * np.where(cut, 0.0, g - alpha * next_log_prob[i])
        k = np.where(terminal > 0, margin, np.where(cut, 0, k + 1))
        returns[i], known[i] = g, k
    mask = known >= margin
    if not mask.any():
        return None
    qs, gs = q_min[mask], returns[mask]
    varies = qs.size > 2 and qs.std() > 1e-9 and gs.std() > 1e-9
    corr = float(np.corrcoef(qs, gs)[0, 1]) if varies else float("nan")
    rms = float(np.sqrt(np.mean((qs - gs) ** 2)))
    return QCheck(int(mask.sum()), float(qs.mean()), float(gs.mean()), rms, corr, float(spread[mask].mean()))


class QCheckCallback(BaseCallback):
    """Every `every_steps` env steps: print and log `q_versus_returns` (tags q/*) and append it to qcheck.csv."""

    def __init__(self, run: Any, every_steps: int, verbose: int = 1) -> None:
        super().__init__(verbose)
        self.run = run
        self.every = int(every_steps)
        self.next_check: int | None = None

    def _on_training_start(self) -> None:
        self.next_check = (self.num_timesteps // self.every + 1) * self.every

    def _on_step(self) -> bool:
        if self.next_check is None or self.num_timesteps < self.next_check:
            return True
        self.next_check = (self.num_timesteps // self.every + 1) * self.every
        check = q_versus_returns(self.model)
        if check is None:
            return True
        frozen = bool(getattr(self.model, "actor_frozen", lambda: False)())
        bc = float(getattr(self.model, "bc_weight", lambda: 0.0)())
        for key in ("q_mean", "return_mean", "rms_error", "correlation", "critic_spread"):
            self.logger.record(f"q/{key}", getattr(check, key))
        self.run.append_csv(
            "qcheck.csv",
            {
                "step": self.num_timesteps,
                "gradient_steps": int(self.model._n_updates),
                "actor_frozen": int(frozen),
                "bc_weight": bc,
                **{
                    k: getattr(check, k)
                    for k in ("n", "q_mean", "return_mean", "rms_error", "correlation", "critic_spread")
                },
            },
        )
        if self.verbose:
            state = "actor frozen" if frozen else f"bc weight {bc:.3g}"
            print(f"q check @ {self.num_timesteps} ({self.model._n_updates} gradient steps, {state}): {check.line()}")
        return True
