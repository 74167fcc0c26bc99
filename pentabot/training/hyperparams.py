"""Hyperparameter files (training/hyperparams/<algo>_<scenario>.yaml): schema, loading, validation.

A file holds the settings common to all algorithms at the top level and the algorithm's own
settings in a table named after it (`ppo:`, `sac:`, `tqc:` or `crossq:`); an unknown key anywhere
is an error that names it. SAC, TQC and CrossQ (the last two from sb3-contrib) share the
off-policy keys; TQC adds its quantile critics, CrossQ drops the target network (no `tau`) and
adds batch renormalization and a policy delay.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pentabot.config import Field, load_file, validate
from pentabot.errors import ConfigError, UsageError
from pentabot.model.observation import SUPPORTED_VERSIONS
from pentabot.sim.domain import DOMAIN_KEYS

ALGOS = ("ppo", "sac", "tqc", "crossq")
OFF_POLICY_ALGOS = ("sac", "tqc", "crossq")
HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"


def _load_adapt_text(value: Any) -> str | None:
    if value == "":
        return None
    from pentabot.model.controllers.load_adapt import LoadAdaptSettings

    try:
        LoadAdaptSettings.from_text(str(value))
    except ValueError as exc:
        return str(exc)
    return None


def _positive_int_list(value: Any) -> str | None:
    if (
        not isinstance(value, list)
        or not value
        or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in value)
    ):
        return "must be a non-empty list of positive integers (layer widths)"
    return None


def _ent_coef(value: Any) -> str | None:
    if isinstance(value, str):
        if value == "auto" or (value.startswith("auto_") and _is_float(value[5:])):
            return None
        return "must be a number, 'auto' or 'auto_<initial value>'"
    if value < 0:
        return "must be >= 0"
    return None


def _target_entropy(value: Any) -> str | None:
    if isinstance(value, str):
        return None if value == "auto" else "must be a number (e.g. -10: less exploration noise) or 'auto' (-n_coils)"
    return None


def _is_float(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


COMMON_SCHEMA: dict[str, Any] = {
    "algo": Field(str, required=True, choices=ALGOS, doc="ppo, sac, tqc or crossq"),
    "scenario": Field(str, required=True, doc="scenario the file is tuned for: 2d, 3d, transport or a path"),
    "n_envs": Field(int, default=64, min=1, max=4096, doc="parallel environments in the batched VecEnv"),
    "torch_threads": Field(int, default=1, min=1, max=64, doc="torch.set_num_threads during training"),
    "normalize_obs": Field(
        bool, default=False, doc="wrap the env in VecNormalize (statistics are exported in the graph)"
    ),
    "net_arch": Field(list, default=[64, 64], check=_positive_int_list, doc="hidden layer widths of actor and critic"),
    "activation": Field(str, default="tanh", choices=("tanh", "relu", "elu"), doc="hidden-layer activation"),
    "checkpoint_every_steps": Field(int, default=500_000, min=1, doc="env steps between checkpoints"),
    "obs_version": Field(
        int,
        default=1,
        choices=SUPPORTED_VERSIONS,
        doc="observation layout version (pentabot.model.observation); 2 adds the error integral and average action, "
        "3 also the position and action of 8 earlier control steps",
    ),
    "load_adapt": Field(
        str, default="", check=_load_adapt_text,
        doc="adaptive load gain in the training envs' loop, e.g. 'rate 50 vel 0 clip 0.005 min 0.5 max 3' "
        "(load_adapt.py; the export runs the policy with it); '' = none",
    ),
    # Warm start (pentabot.training.warm_start): a shipped policy's actor, a critic-only warm-up, a domain ramp.
    "init_policy": Field(
        str, default="", doc="PPO, SAC, TQC: copy this exported PPO policy's actor (path or shipped name) first"
    ),
    "actor_warmup_steps": Field(
        int, default=0, min=0, doc="PPO, SAC, TQC: env steps with the actor frozen (the critic learns)"
    ),
    "curriculum_from_phase": Field(
        int, default=1, min=1, max=3, doc="start the 3-phase reward curriculum here (a warm-started actor: 3)"
    ),
    "domain_ramp_steps": Field(
        int, default=0, min=0, doc="env steps over which the domain ranges widen from 0 to full"
    ),
    "finetune_replay": Field(
        str,
        default="matching",
        choices=("matching", "always", "never"),
        doc="an off-policy fine-tune (--from) starts with the source's replay buffer: only if it was rewarded as "
        "the fine-tune rewards (matching), whatever its rewards (always: a critic that has seen the falls), or not",
    ),
    "policy_average_steps": Field(
        int,
        default=0,
        min=0,
        doc="env steps an exponential moving average of the actor's weights spans (policy_average.py): each "
        "evaluation also scores the average, best/ keeps whichever is better; 0 = off",
    ),
    # Uniform domain randomization over the robustness bench's ranges (pentabot.sim.domain); defaults = off.
    "domain": {key: Field(float, default=d, min=lo, max=hi, doc=doc) for key, (d, lo, hi, doc) in DOMAIN_KEYS.items()},
    "randomize": {
        # Domain randomization (pentabot.sim.physics.BallPhysics.randomize): per-env relative std, 0 = off.
        "mass": Field(float, default=0.0, min=0.0, max=1.0, doc="relative std of the ball (+payload) mass"),
        "k": Field(float, default=0.0, min=0.0, max=1.0, doc="relative std of the field constant k"),
        "coil_r": Field(float, default=0.0, min=0.0, max=1.0, doc="relative std of the coil resistance"),
        "coil_l": Field(float, default=0.0, min=0.0, max=1.0, doc="relative std of the coil inductance"),
        "drag": Field(float, default=0.0, min=0.0, max=1.0, doc="relative std of the drag"),
    },
    "eval": {
        "every_steps": Field(int, default=250_000, min=1, doc="env steps between bench evaluations"),
        "n_targets": Field(int, default=4, min=1, max=100, doc="targets in the evaluation's target sequence"),
        "dwell_s": Field(float, default=2.0, min=0.05, doc="seconds each evaluation target is held"),
        "seed": Field(
            int, default=12345, min=0, doc="seed of the evaluation's target sequence (fixed across evaluations)"
        ),
        "success_weight": Field(
            float, default=0.05, min=0.0, doc="score = mean relative error - success_weight * success fraction"
        ),
        "contact_step_cost": Field(
            float, default=0.0, min=0.0,
            doc="score + this per control period with the ball touching a wall (best/ avoids a policy that grazes)",
        ),
        "extra_scenarios": Field(
            list, default=[], doc="more scenarios (names or files) the score averages over, e.g. [transport]"
        ),
        "best_from_steps": Field(
            int,
            default=0,
            min=0,
            doc="evaluations up to this env step are recorded, never kept as best/ (a warm start: actor_warmup_steps)",
        ),
    },
}

# The keys SAC, TQC and CrossQ share (stable-baselines3 OffPolicyAlgorithm and SAC's entropy tuning).
_OFF_POLICY: dict[str, Any] = {
    "learning_rate": Field(float, default=3e-4, min=0.0, doc="Adam step size"),
    "buffer_size": Field(int, default=300_000, min=1, doc="replay buffer transitions"),
    "learning_starts": Field(
        int, default=10_000, min=0, doc="env steps of uniform random actions before the first update"
    ),
    "batch_size": Field(int, default=256, min=1, doc="minibatch size"),
    "tau": Field(float, default=0.005, min=0.0, max=1.0, doc="target network soft-update rate"),
    "gamma": Field(float, default=0.98, min=0.0, max=1.0, doc="discount"),
    "train_freq": Field(int, default=1, min=1, doc="VecEnv steps between updates"),
    "gradient_steps": Field(
        int,
        default=4,
        min=-1,
        doc="gradient steps per update (-1: as many as env steps); update-to-data = this / (n_envs * train_freq)",
    ),
    "ent_coef": Field((str, float), default="auto", check=_ent_coef, doc="entropy coefficient or 'auto'"),
    "target_entropy": Field(
        (str, float), default="auto", check=_target_entropy, doc="entropy target of ent_coef auto: 'auto' or a number"
    ),
    "log_std_init": Field(float, default=-3.0, doc="initial log std (gSDE; and a warm-started actor's noise)"),
    "actor_lr_scale": Field(
        float, default=1.0, min=1e-6, max=1.0, doc="actor step size = learning_rate * this (warm-started actor: small)"
    ),
}

# SAC only (pentabot.training.regularized_sac): critic pre-training and a BC pull toward the copied actor.
_SAC_WARM_START: dict[str, Any] = {
    "critic_warmup_gradient_steps": Field(
        int,
        default=0,
        min=0,
        doc="gradient steps per update while the actor is frozen (critic only; 0: gradient_steps, SB3's loop)",
    ),
    "start_actions": Field(
        str,
        default="uniform",
        choices=("uniform", "policy"),
        doc="actions before learning_starts: SB3's uniform random ones, or the (warm-started) actor's",
    ),
    "bc_weight_start": Field(
        float,
        default=0.0,
        min=0.0,
        doc="weight of the BC term (mean squared action difference to the copied actor) at the actor's release; "
        "> 0 also divides SAC's actor loss by mean |Q| (TD3+BC); needs init_policy",
    ),
    "bc_weight_end": Field(float, default=0.0, min=0.0, doc="BC weight after bc_decay_steps (<= bc_weight_start)"),
    "bc_decay_steps": Field(
        int, default=0, min=0, doc="env steps after the release over which the BC weight goes from start to end"
    ),
    "q_report_every_steps": Field(
        int, default=0, min=0, doc="env steps between Q-vs-discounted-return checks (printed, qcheck.csv); 0: off"
    ),
}

ALGO_SCHEMAS: dict[str, dict[str, Any]] = {
    "ppo": {
        "learning_rate": Field(float, default=3e-4, min=0.0, doc="Adam step size"),
        "n_steps": Field(int, default=128, min=1, doc="rollout length per env between updates"),
        "batch_size": Field(int, default=4096, min=2, doc="minibatch size"),
        "n_epochs": Field(int, default=5, min=1, doc="passes over each rollout"),
        "gamma": Field(float, default=0.98, min=0.0, max=1.0, doc="discount"),
        "gae_lambda": Field(float, default=0.95, min=0.0, max=1.0, doc="GAE lambda"),
        "clip_range": Field(float, default=0.2, min=0.0, doc="PPO clip range"),
        "ent_coef": Field(float, default=0.0, min=0.0, doc="entropy bonus"),
        "vf_coef": Field(float, default=0.5, min=0.0, doc="value-loss weight"),
        "max_grad_norm": Field(float, default=0.5, min=0.0, doc="gradient clipping"),
        "target_kl": Field(float, default=0.0, min=0.0, doc="early-stop KL per update; 0 turns it off"),
        "log_std_init": Field(float, default=-0.5, doc="initial log standard deviation of the Gaussian policy"),
    },
    "sac": {**_OFF_POLICY, **_SAC_WARM_START},
    "tqc": {
        **_OFF_POLICY,
        "n_quantiles": Field(int, default=25, min=2, max=200, doc="quantiles per critic network"),
        "n_critics": Field(int, default=2, min=1, max=10, doc="critic networks"),
        "top_quantiles_to_drop_per_net": Field(
            int, default=2, min=0, doc="largest quantiles dropped per net from the target (overestimation control)"
        ),
    },
    "crossq": {
        **{k: v for k, v in _OFF_POLICY.items() if k != "tau"},  # no target network
        "learning_rate": Field(float, default=1e-3, min=0.0, doc="Adam step size (Adam beta1 0.5 as in CrossQ)"),
        "policy_delay": Field(int, default=3, min=1, doc="critic updates per actor update"),
        "critic_net_arch": Field(
            list, default=[256, 256], check=_positive_int_list, doc="critic widths (CrossQ likes them wide)"
        ),
        "batch_norm_momentum": Field(float, default=0.01, min=0.0, max=1.0, doc="BatchRenorm statistics rate"),
        "renorm_warmup_steps": Field(int, default=100_000, min=0, doc="BatchRenorm steps before running statistics"),
    },
}


def schema_for(algo: str) -> dict[str, Any]:
    """The full schema of a hyperparameter file for `algo`."""
    if algo not in ALGOS:
        raise UsageError(f"unknown algorithm {algo!r}; choose one of {', '.join(ALGOS)}")
    return {**COMMON_SCHEMA, algo: ALGO_SCHEMAS[algo]}


def default_path(scenario: str, algo: str) -> Path:
    """The shipped hyperparameter file for a scenario name and algorithm."""
    return HYPERPARAMS_DIR / f"{algo}_{scenario}.yaml"


def load_hyperparams(path: str | Path, algo: str) -> dict[str, Any]:
    """Load and validate a hyperparameter file for `algo`; returns it with defaults filled in."""
    data = load_file(path)
    return validate_hyperparams(data, algo, where=str(path))


def validate_hyperparams(data: dict[str, Any], algo: str, where: str = "") -> dict[str, Any]:
    """Validate a hyperparameter dict (e.g. a run folder's saved config) for `algo`."""
    if algo not in ALGOS:
        raise UsageError(f"unknown algorithm {algo!r}; choose one of {', '.join(ALGOS)}")
    other = [a for a in ALGOS if a != algo and a in data]
    if other:
        raise ConfigError(f"{where}: has a '{other[0]}:' table but the algorithm is {algo}; use the {algo} file")
    cfg = validate(data, schema_for(algo), where=where)
    if cfg["algo"] != algo:
        raise ConfigError(f"{where}: 'algo' is {cfg['algo']!r} but training asked for {algo!r}")
    if cfg["init_policy"] and algo == "crossq":
        raise ConfigError(f"{where}: 'init_policy' is not supported for crossq (its actor has batch-renorm layers)")
    if algo == "sac":
        _check_sac_warm_start(cfg, where)
    if algo == "tqc" and cfg["tqc"]["top_quantiles_to_drop_per_net"] >= cfg["tqc"]["n_quantiles"]:
        raise ConfigError(f"{where}: 'tqc.top_quantiles_to_drop_per_net' must be below 'tqc.n_quantiles'")
    if algo == "ppo":
        rollout = cfg["n_envs"] * cfg["ppo"]["n_steps"]
        if cfg["ppo"]["batch_size"] > rollout:
            raise ConfigError(
                f"{where}: 'ppo.batch_size' = {cfg['ppo']['batch_size']} exceeds the rollout n_envs*n_steps = {rollout}"
            )
    return cfg


def _check_sac_warm_start(cfg: dict[str, Any], where: str) -> None:
    sac = cfg["sac"]
    if sac["bc_weight_start"] > 0 and not cfg["init_policy"]:
        raise ConfigError(
            f"{where}: 'sac.bc_weight_start' > 0 pulls the actor toward the copied one: set 'init_policy' or make it 0"
        )
    if sac["bc_weight_end"] > sac["bc_weight_start"]:
        raise ConfigError(f"{where}: 'sac.bc_weight_end' must not exceed 'sac.bc_weight_start' (the weight decays)")
    if sac["critic_warmup_gradient_steps"] > 0 and cfg["actor_warmup_steps"] == 0:
        raise ConfigError(
            f"{where}: 'sac.critic_warmup_gradient_steps' needs 'actor_warmup_steps' > 0 (critic-only updates run "
            "while the actor is frozen)"
        )
