"""The training algorithms by name: stable-baselines3 PPO and SAC (as RegularizedSAC), sb3-contrib TQC and CrossQ.

One place maps a hyperparameter file's `algo` to its class and turns the file's table into the
constructor's arguments, so training, resuming, export and the warm start agree on it.
TQC is SAC with distributional (quantile) critics whose top quantiles are dropped from the
target; CrossQ is SAC without target networks, with batch renormalization in actor and critic.
All three share SAC's tanh-squashed Gaussian actor (`policy.actor.latent_pi` -> `mu`).
"""

from __future__ import annotations

from typing import Any

from pentabot.errors import UsageError
from pentabot.training.hyperparams import ALGOS, OFF_POLICY_ALGOS


def algo_class(algo: str) -> Any:
    """The SB3 (or sb3-contrib) class of `algo`; a one-line error if sb3-contrib is missing."""
    if algo not in ALGOS:
        raise UsageError(f"unknown algorithm {algo!r}; choose one of {', '.join(ALGOS)}")
    if algo in ("ppo", "sac"):
        from stable_baselines3 import PPO

        from pentabot.training.regularized_sac import RegularizedSAC

        return PPO if algo == "ppo" else RegularizedSAC
    try:
        import sb3_contrib
    except ImportError:
        raise UsageError(
            f"algorithm {algo} needs sb3-contrib: install the train extra (pip install 'pentabot[train]')"
        ) from None
    return sb3_contrib.TQC if algo == "tqc" else sb3_contrib.CrossQ


def is_off_policy(algo: str) -> bool:
    """SAC, TQC and CrossQ: replay buffer, squashed actor."""
    return algo in OFF_POLICY_ALGOS


def model_arguments(algo: str, cfg: dict[str, Any], activation: Any) -> dict[str, Any]:
    """Constructor keyword arguments (policy_kwargs included) from a validated config for `algo`."""
    arch = list(cfg["net_arch"])
    kw = dict(cfg[algo])
    log_std_init = kw.pop("log_std_init")
    kw.pop("actor_lr_scale", None)  # applied after construction (scale_actor_learning_rate)
    kw.pop("q_report_every_steps", None)  # a callback's (pentabot.training.regularized_sac.QCheckCallback)
    policy_kwargs: dict[str, Any] = {"activation_fn": activation, "log_std_init": log_std_init}
    if algo == "ppo":
        kw["target_kl"] = kw.pop("target_kl") or None
        policy_kwargs["net_arch"] = {"pi": arch, "vf": arch}
    elif algo == "sac":
        policy_kwargs["net_arch"] = {"pi": arch, "qf": arch}
    elif algo == "tqc":
        policy_kwargs["net_arch"] = {"pi": arch, "qf": arch}
        policy_kwargs["n_quantiles"] = kw.pop("n_quantiles")
        policy_kwargs["n_critics"] = kw.pop("n_critics")
    else:  # crossq
        policy_kwargs["net_arch"] = {"pi": arch, "qf": list(kw.pop("critic_net_arch"))}
        policy_kwargs["batch_norm_momentum"] = kw.pop("batch_norm_momentum")
        policy_kwargs["renorm_warmup_steps"] = kw.pop("renorm_warmup_steps")
    return {**kw, "policy_kwargs": policy_kwargs}


def has_squashed_actor(model: Any) -> bool:
    """True for a SAC-family model (a `policy.actor` with `latent_pi` and `mu`)."""
    actor = getattr(getattr(model, "policy", None), "actor", None)
    return actor is not None and hasattr(actor, "latent_pi") and hasattr(actor, "mu")


def scale_actor_learning_rate(model: Any, scale: float) -> None:
    """Make the SAC-family actor's Adam steps `scale` times the critic's.

    SB3 sets one learning rate on actor and critic optimizers before every update, so the actor's
    optimizer scales it for the duration of its own step (the critic keeps the full rate: a copied
    actor needs a critic that learns fast and an actor that moves slowly)."""
    if scale == 1.0:
        return
    optimizer = model.actor.optimizer
    step = optimizer.step

    def scaled_step(*args: Any, **kwargs: Any) -> Any:
        saved = [g["lr"] for g in optimizer.param_groups]
        for g in optimizer.param_groups:
            g["lr"] = g["lr"] * scale
        try:
            return step(*args, **kwargs)
        finally:
            for g, lr in zip(optimizer.param_groups, saved, strict=True):
                g["lr"] = lr

    optimizer.step = scaled_step
