"""Training a policy with stable-baselines3 on the batched simulator: PPO (2D), SAC/TQC/CrossQ (3D), with the
three-phase curriculum.

`train(TrainOptions(...))` is what `pentabot train` runs. Everything that can be wrong with the
input (scenario, algorithm, hyperparameter file, a run folder to resume) is checked before the
first environment step, so a bad call fails in a second with a message, not after an hour.
"""

from __future__ import annotations

import contextlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from collections.abc import Callable, Iterator

from pentabot.errors import PentabotError, UsageError
from pentabot.training.hyperparams import ALGOS, HYPERPARAMS_DIR, default_path, load_hyperparams, validate_hyperparams
from pentabot.training.run_folder import RunFolder, create_run, open_run

# The paper's 2D accuracy (SPEC section 6): relative mean error per axis.
PAPER_2D_REL_ERROR = (0.05, 0.0608)
# The paper gives no 3D figure: its 2D one per axis, the horizontal limit on x and y, the vertical one on z.
PAPER_3D_REL_ERROR = (0.05, 0.05, 0.0608)


def source_load_adapt(from_run: str, source: RunFolder) -> str | None:
    """The adaptive load gain (load_adapt.LoadAdaptSettings text) the source of a fine-tune runs
    with: its run's own record, or, for a shipped run checkpoint, its policy's ONNX metadata (the
    gain is set at export, so a shipped archive does not hold it). None when it has none."""
    got = source.meta.get("load_adapt")
    if got:
        return str(got)
    from pentabot.model.controllers.onnx_policy import LOAD_ADAPT_KEY
    from pentabot.policies import find_shipped, policy_metadata

    shipped = find_shipped(f"{Path(from_run).stem}.onnx")
    return policy_metadata(shipped).get(LOAD_ADAPT_KEY) if shipped is not None else None


@dataclass
class TrainOptions:
    """What to train and how; `pentabot train`'s flags map one to one onto these fields."""

    scenario: str = "2d"
    """scenario name (2d, 3d, transport) or path of a scenario TOML file"""
    algo: str = "ppo"
    """ppo, sac, tqc or crossq"""
    config: str | None = None
    """hyperparameter YAML; default training/hyperparams/<algo>_<scenario>.yaml"""
    steps_per_phase: int = 5_000_000
    """env steps in each of the three curriculum phases (the paper's 5e6)"""
    seed: int = 0
    remap: bool = True
    """action remapping (SPEC section 5); off for the ablation"""
    runs_dir: Path = Path("runs")
    name: str | None = None
    """run folder suffix; default a timestamp"""
    resume: str | None = None
    """continue this run folder from its latest checkpoint (its own settings are used)"""
    n_envs: int | None = None
    """override the file's n_envs"""
    eval_every: int | None = None
    """override eval.every_steps"""
    torch_threads: int | None = None
    """override torch_threads"""
    from_run: str | None = None
    """fine-tune: start from this run folder, run archive (.zip) or shipped run checkpoint name, on `scenario`
    (e.g. an identified rig.toml) with the source's hyperparameters and randomization centred on that scenario"""
    finetune_steps: int = 1_000_000
    """env steps of a fine-tune (--from), all in the curriculum's last phase"""
    max_wall_s: float | None = None
    """stop (evaluate, save, summarize) once training has run this long; None: the step budget only"""
    max_cpu_s: float | None = None
    """the same on this process's CPU time (all threads): a budget a loaded machine does not shrink"""
    progress: bool = True
    """show a tqdm progress bar"""
    verbose: int = 0
    argv: list[str] | None = field(default=None, repr=False)
    """the command line to record (default sys.argv)"""
    on_eval: Callable[[int, Any], bool] | None = field(default=None, repr=False)
    """called after each training-time evaluation with (env steps, EvalResult); returning True stops the run
    early (it still gets its final evaluation, final/ and latest/): `pentabot sweep`'s early stopping"""


@dataclass
class TrainResult:
    """Where the run is and how it went."""

    run: RunFolder
    total_steps: int
    wall_s: float
    env_steps_per_s: float
    best_score: float
    stopped_early: bool = False


def resolve_config_path(scenario: Any, scenario_arg: str, algo: str) -> Path:
    """The default hyperparameter file: <algo>_<scenario name>.yaml, else <algo>_<dim>d.yaml."""
    for candidate in (
        default_path(scenario_arg, algo),
        default_path(str(scenario.name), algo),
        default_path(f"{scenario.dim}d", algo),
    ):
        if candidate.is_file():
            return candidate
    raise UsageError(
        f"no hyperparameter file for {algo} on scenario {scenario.name!r} in {HYPERPARAMS_DIR}; pass one with --config"
    )


@dataclass
class _Prepared:
    """Everything checked and resolved before training starts."""

    scenario: Any
    scenario_arg: str
    algo: str
    cfg: dict[str, Any]
    seed: int
    remap: bool
    steps_per_phase: int
    run: RunFolder | None  # None until created (a new run is created only after all checks pass)
    resume_dir: Path | None
    config_source: str = ""  # the hyperparameter file the config came from
    phases: tuple[tuple[float, float], ...] = ()  # the curriculum (default: the paper's three phases)
    source: tuple[RunFolder, str] | None = None  # fine-tune: the run and model kind to start from

    def __post_init__(self) -> None:
        if not self.phases:
            from pentabot.training.curriculum import PAPER_PHASES

            self.phases = PAPER_PHASES


def _latest_steps(run: RunFolder) -> int:
    """The env steps `run`'s latest/ was saved at (0 where it does not say)."""
    return int(run.latest_state().get("num_timesteps", 0))


def _refuse_finished(run: RunFolder, total: int, done: int) -> None:
    """`--resume` of a run that has run its planned steps: nothing to do, and SB3 would fail on it."""
    if done >= total > 0:
        raise UsageError(
            f"{run.path} has already run its planned {total} env steps ({done} done): nothing to resume. "
            f"To train it further, fine-tune it: pentabot train --from {run.path} --steps N"
        )


def _prepare(opts: TrainOptions) -> _Prepared:
    from pentabot.model.scenario import load_scenario

    if opts.resume:
        run = open_run(opts.resume)
        meta = run.meta
        algo = str(meta["algo"])
        if algo not in ALGOS:
            raise UsageError(f"{run.path}: unknown algorithm {algo!r} in meta.json")
        cfg = validate_hyperparams(run.config(), algo, where=str(run.config_path))
        run.find_model("latest")
        scenario_arg = str(meta.get("scenario_source", meta["scenario"]))
        scenario = load_scenario(scenario_arg)
        phases: tuple[tuple[float, float], ...] = tuple((float(a), float(b)) for a, b in meta.get("phases", ()))
        prepared = _Prepared(
            scenario,
            scenario_arg,
            algo,
            cfg,
            int(meta["seed"]),
            bool(meta["remap"]),
            int(meta["steps_per_phase"]),
            run,
            run.path,
            phases=phases,
        )
        # refused before the envs and the model are built (seconds, and a replay buffer of ~100 MB)
        _refuse_finished(run, prepared.steps_per_phase * len(prepared.phases), _latest_steps(run))
        return prepared
    if opts.from_run:
        return _prepare_finetune(opts)
    if opts.algo not in ALGOS:
        raise UsageError(f"unknown algorithm {opts.algo!r}; choose one of {', '.join(ALGOS)}")
    if opts.steps_per_phase <= 0:
        raise UsageError(f"--steps-per-phase must be positive, got {opts.steps_per_phase}")
    scenario = load_scenario(opts.scenario)
    path = Path(opts.config) if opts.config else resolve_config_path(scenario, opts.scenario, opts.algo)
    cfg = load_hyperparams(path, opts.algo)
    _override(cfg, opts, opts.algo, str(path))
    from pentabot.training.curriculum import PAPER_PHASES

    return _Prepared(
        scenario,
        opts.scenario,
        opts.algo,
        cfg,
        int(opts.seed),
        bool(opts.remap),
        int(opts.steps_per_phase),
        None,
        None,
        str(path),
        phases=PAPER_PHASES[int(cfg["curriculum_from_phase"]) - 1 :],
    )


def _override(cfg: dict[str, Any], opts: TrainOptions, algo: str, where: str) -> None:
    """Apply the command line's --n-envs / --eval-every / --threads to a config and recheck it."""
    if opts.n_envs is not None:
        if opts.n_envs < 1:
            raise UsageError(f"--n-envs must be >= 1, got {opts.n_envs}")
        cfg["n_envs"] = int(opts.n_envs)
    if opts.eval_every is not None:
        if opts.eval_every < 1:
            raise UsageError(f"--eval-every must be >= 1, got {opts.eval_every}")
        cfg["eval"]["every_steps"] = int(opts.eval_every)
    if opts.torch_threads is not None:
        cfg["torch_threads"] = int(opts.torch_threads)
    # Recheck cross-field rules after overrides (e.g. PPO batch size vs rollout size).
    validate_hyperparams(cfg, algo, where=f"{where} (with command-line overrides)")


def _prepare_finetune(opts: TrainOptions) -> _Prepared:
    """--from: the source run's settings on the given scenario, in the curriculum's last phase."""
    from pentabot.model.observation import observation_dim
    from pentabot.model.scenario import load_scenario
    from pentabot.training.curriculum import PAPER_PHASES
    from pentabot.training.run_archive import open_source

    if opts.finetune_steps <= 0:
        raise UsageError(f"--steps must be positive, got {opts.finetune_steps}")
    source, kind = open_source(str(opts.from_run), Path(opts.runs_dir) / ".from")
    meta = source.meta
    algo = str(meta["algo"])
    cfg = validate_hyperparams(source.config(), algo, where=str(source.config_path))
    config_source = f"{source.config_path} (from {opts.from_run})"
    if opts.config:
        cfg = _finetune_config(opts.config, algo, cfg, str(opts.from_run))
        config_source = f"{opts.config} (from {opts.from_run})"
    _override(cfg, opts, algo, str(source.config_path))
    # The source already learned the full ranges: no warm start, no ramp from zero again; a --config written
    # for the fine-tune may still freeze the actor while the critic relearns (a new reward), or ramp.
    warmup = int(cfg["actor_warmup_steps"]) if opts.config else 0
    ramp = int(cfg["domain_ramp_steps"]) if opts.config else 0
    cfg.update(init_policy="", actor_warmup_steps=warmup, domain_ramp_steps=ramp)
    cfg["eval"]["best_from_steps"] = warmup  # evaluations while frozen are the source's model, never best
    scenario_arg = opts.scenario or str(meta.get("scenario_source", meta["scenario"]))
    scenario = load_scenario(scenario_arg)
    version = int(cfg["obs_version"])
    want_obs = int(meta.get("obs_dim", observation_dim(scenario, version)))
    if observation_dim(scenario, version) != want_obs or int(meta.get("n_coils", scenario.n_coils)) != scenario.n_coils:
        raise UsageError(
            f"--from {opts.from_run}: it was trained on a {meta.get('n_coils')}-coil rig ({meta['scenario']}); "
            "scenario "
            f"'{scenario.name}' has {scenario.n_coils} coils and {scenario.dim} axes: fine-tune a run of the same rig"
        )
    source.find_model(kind)
    _retime_discount(cfg, algo, float(meta.get("control_period_s", scenario.control_period_s)),
                     float(scenario.control_period_s), int(opts.finetune_steps))
    return _Prepared(
        scenario,
        scenario_arg,
        algo,
        cfg,
        int(opts.seed),
        bool(meta.get("remap", True)),
        int(opts.finetune_steps),
        None,
        None,
        config_source,
        phases=PAPER_PHASES[-1:],
        source=(source, kind),
    )


# What a fine-tune's own hyperparameter file must share with its source: the weights it loads have these shapes.
FINETUNE_SAME_KEYS = ("net_arch", "activation", "obs_version", "normalize_obs")
FINETUNE_SAME_ALGO_KEYS = {"crossq": ("critic_net_arch",), "tqc": ("n_quantiles", "n_critics")}


def _finetune_config(path: str | Path, algo: str, source_cfg: dict[str, Any], from_run: str) -> dict[str, Any]:
    """--from with --config: the fine-tune's hyperparameters from that file (e.g. a smaller step size to
    settle a policy), refused where they would not fit the source's networks."""
    cfg = load_hyperparams(path, algo)  # refuses a file for another algorithm, naming both
    keys = [(k, cfg[k], source_cfg[k]) for k in FINETUNE_SAME_KEYS]
    keys += [(f"{algo}.{k}", cfg[algo][k], source_cfg[algo][k]) for k in FINETUNE_SAME_ALGO_KEYS.get(algo, ())]
    for key, mine, theirs in keys:
        if mine != theirs:
            raise UsageError(f"--config {path}: '{key}' is {mine!r} but --from {from_run} was trained with "
                             f"{theirs!r}; the fine-tune loads its weights, so make them equal")
    return cfg


CRITIC_RETIME_STEPS = 300_000  # critic-only steps after a period change (at most a fifth of the fine-tune)


def _retime_discount(cfg: dict[str, Any], algo: str, source_period_s: float, period_s: float, steps: int) -> None:
    """Fine-tuning at another control period: keep the discount's time constant, not its per-step value.

    gamma = 0.99 at 10 ms looks ~1 s ahead; kept as is at 1 ms it would look 0.1 s ahead, and the
    policy would learn to ignore anything slower than that. So gamma (and PPO's GAE lambda) become
    gamma ** (period / source period); the values the source's critic learned are then on another
    scale (10x as many steps per second), so the actor is frozen while the critic relearns them.
    """
    from pentabot.model.scenario import load_scenario, same_timing

    if same_timing(source_period_s, period_s):
        return
    ratio = period_s / source_period_s
    sect = cfg[algo]
    changed = [("gamma", sect["gamma"])] + ([("gae_lambda", sect["gae_lambda"])] if "gae_lambda" in sect else [])
    for key, value in changed:
        sect[key] = float(value) ** ratio
    cfg["actor_warmup_steps"] = min(CRITIC_RETIME_STEPS, steps // 5)
    # an evaluation scenario at the source's period would run the policy at a period it no longer has
    extra = [str(x) for x in cfg["eval"].get("extra_scenarios", [])]
    kept = [x for x in extra if same_timing(load_scenario(x).control_period_s, period_s)]
    if kept != extra:
        cfg["eval"]["extra_scenarios"] = kept
        print(f"fine-tune: evaluation scenarios {', '.join(sorted(set(extra) - set(kept)))} dropped "
              f"(another control period than {period_s * 1e3:g} ms)")
    print(
        f"fine-tune at {period_s * 1e3:g} ms from a {source_period_s * 1e3:g} ms run: "
        + ", ".join(f"{k} {v:g} -> {sect[k]:.6g}" for k, v in changed)
        + f" (the same time constants); actor frozen for the first {cfg['actor_warmup_steps']} steps"
    )


def _apply_discount(model: Any, cfg: dict[str, Any], algo: str) -> None:
    """Set a loaded model's discount (and GAE lambda) to the config's: a saved model keeps its own."""
    model.gamma = float(cfg[algo]["gamma"])
    buf = getattr(model, "rollout_buffer", None)
    if algo == "ppo":
        model.gae_lambda = float(cfg[algo]["gae_lambda"])
        if buf is not None:
            buf.gamma, buf.gae_lambda = model.gamma, model.gae_lambda


def _make_env(p: _Prepared) -> Any:
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from pentabot.model.controllers.load_adapt import LoadAdaptSettings
    from pentabot.sim.vec_env import PentabotVecEnv

    sigma_p, sigma_v = p.phases[0]
    randomize = {k: float(v) for k, v in p.cfg["randomize"].items() if v > 0} or None
    env: Any = PentabotVecEnv(
        p.scenario,
        int(p.cfg["n_envs"]),
        seed=p.seed,
        remap=p.remap,
        sigma_p=sigma_p,
        sigma_v=sigma_v,
        randomize=randomize,
        domain=p.cfg["domain"],
        obs_version=int(p.cfg["obs_version"]),
        load_adapt=LoadAdaptSettings.from_text(p.cfg["load_adapt"]) if p.cfg["load_adapt"] else None,
    )
    env = VecMonitor(env)
    if p.cfg["normalize_obs"]:
        env = VecNormalize(env, norm_obs=True, norm_reward=False, clip_obs=10.0)
    return env


def _activation(name: str) -> Any:
    from torch import nn

    return {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU}[name]


def _new_model(p: _Prepared, env: Any, tb_dir: Path) -> Any:
    from pentabot.training.algorithms import algo_class, model_arguments, scale_actor_learning_rate

    model = algo_class(p.algo)(
        "MlpPolicy",
        env,
        seed=p.seed,
        tensorboard_log=str(tb_dir),
        device="cpu",
        verbose=0,
        **model_arguments(p.algo, p.cfg, _activation(p.cfg["activation"])),
    )
    if p.algo != "ppo":
        scale_actor_learning_rate(model, float(p.cfg[p.algo]["actor_lr_scale"]))
    return model


# What a fine-tune (--from) of an off-policy run takes from its config rather than from the saved model.
FINETUNE_OFF_POLICY_KEYS = ("learning_rate", "batch_size", "gradient_steps", "train_freq")


def _load_model(p: _Prepared, run: RunFolder, env: Any, kind: str = "latest", tb_dir: Path | None = None) -> Any:
    from stable_baselines3.common.vec_env import VecNormalize

    from pentabot.training.algorithms import algo_class

    latest = run.model_dir(kind)
    if isinstance(env, VecNormalize):
        assert env.venv is not None  # a VecNormalize always wraps an env
        stats = latest / "vecnormalize.pkl"
        if not stats.is_file():
            raise UsageError(f"{run.path}: the run normalizes observations but {stats} is missing")
        loaded = VecNormalize.load(str(stats), env.venv)
        env.obs_rms, env.ret_rms = loaded.obs_rms, loaded.ret_rms
    kw: dict[str, Any] = dict(env=env, device="cpu", tensorboard_log=str(tb_dir or run.tb_dir))
    finetune = p.source is not None
    if finetune:
        # SB3's load reseeds the generators and the env with the seed saved in the model: a fine-tune's
        # --seed would be ignored and every fine-tune of one source would draw the same episodes.
        kw["seed"] = int(p.seed)
    replay: Path | None = latest / "replay_buffer.pkl"
    if finetune and p.algo != "ppo":
        # A saved model keeps its own schedule; a fine-tune runs with its config's (--config, or a copied
        # run's edited config.yaml: e.g. a smaller step size to settle a policy). Its step counter starts at
        # 0, and SB3's learning_starts means uniform random actions, which drop a held ball: none.
        sect = p.cfg[p.algo]
        kw.update({k: sect[k] for k in FINETUNE_OFF_POLICY_KEYS})
        kw["learning_starts"] = 0
        replay, why = source_replay(run, p.scenario, p.phases[-1], str(p.cfg["finetune_replay"]))
        print(f"fine-tune: {why}")
    model = algo_class(p.algo).load(str(latest / "model.zip"), **kw)
    if p.algo == "ppo":
        return model
    from pentabot.training.algorithms import scale_actor_learning_rate

    scale_actor_learning_rate(model, float(p.cfg[p.algo]["actor_lr_scale"]))
    if replay is not None and replay.is_file():
        model.load_replay_buffer(str(replay))
    return model


def source_replay(run: RunFolder, scenario: Any, phase: tuple[float, float],
                  mode: str = "matching") -> tuple[Path | None, str]:
    """The replay buffer an off-policy fine-tune of `run` starts with, and why (one line).

    Its transitions keep the rewards they were given, so by default (`mode` "matching") it comes along
    only if the source rewarded every one of them as the fine-tune will: the curriculum phase `phase`
    (sigma_p, sigma_v) over all the steps the buffer spans, and the same reward terms (band bonus,
    duty-rate cost) in its scenario. "always" keeps it anyway: a buffer filled by the fine-tune's own good
    policy holds no falls, and a critic that never saw one can steer the actor into them (measured on the
    3D CrossQ fine-tune, docs/experiments/sac3d.md). best/ keeps no buffer: the run's newest (latest/)."""
    from pentabot.model.scenario import load_scenario
    from pentabot.training.curriculum import phase_at

    path = run.model_dir("latest") / "replay_buffer.pkl"
    if mode == "never":
        return None, "finetune_replay never: an empty replay buffer, filled by the policy"
    if not path.is_file():
        return None, "the source run kept no replay buffer: an empty one, filled by the policy"
    if mode == "always":
        return path, "finetune_replay always: the source's replay buffer comes along, whatever its rewards"
    meta = run.meta
    end = _latest_steps(run)
    size = int(validate_hyperparams(run.config(), str(meta["algo"]), where=str(run.config_path))[
        str(meta["algo"])]["buffer_size"])
    phases = [tuple(float(v) for v in ph) for ph in meta.get("phases", [])]
    spp = int(meta.get("steps_per_phase", 0))
    if not phases or spp <= 0 or end <= 0:
        return None, "the source run does not say how its replay buffer was rewarded: left behind"
    first, last = (phase_at(t, spp, len(phases)) for t in (max(0, end - size), end))
    span = phases[first : last + 1]  # the phases of the steps it holds, oldest first
    want = tuple(float(v) for v in phase)
    if set(span) != {want}:
        got = ", ".join(f"({a:g}, {b:g})" for a, b in span)
        return None, (f"the source's replay buffer was rewarded with (sigma_p, sigma_v) {got}, the fine-tune with "
                      f"({want[0]:g}, {want[1]:g}): left behind, an empty one filled by the policy")
    try:
        theirs = load_scenario(str(meta.get("scenario_source", meta["scenario"]))).reward
    except PentabotError:
        return None, "the source's scenario file is gone, so its reward is unknown: replay buffer left behind"
    if not _same_reward_terms(theirs, scenario.reward):
        return None, "the source's scenario rewards other terms (band bonus, duty-rate cost): replay buffer left behind"
    return path, f"the source's replay buffer ({min(size, end)} transitions, the same reward) comes along"


def _same_reward_terms(a: Any, b: Any) -> bool:
    """Equal rewards but for the sigmas, which the curriculum sets."""
    import dataclasses

    def rest(r: Any) -> Any:
        return dataclasses.replace(r, sigma_p=0.0, sigma_v_mm_s=0.0)

    return bool(rest(a) == rest(b))


def _saver(model: Any, average: Any = None) -> Callable[..., None]:
    """A function saving the model (and VecNormalize statistics) into a folder; with replay (latest/) also
    the replay buffer and the actor's weight average, what `--resume` needs."""

    def save(folder: Path, replay: bool = False) -> None:
        folder.mkdir(parents=True, exist_ok=True)
        model.save(str(folder / "model.zip"))
        vn = model.get_vec_normalize_env()
        if vn is not None:
            vn.save(str(folder / "vecnormalize.pkl"))
        if replay and hasattr(model, "save_replay_buffer"):
            model.save_replay_buffer(str(folder / "replay_buffer.pkl"))
        if replay and average is not None:
            average.save(folder)

    return save


def train(opts: TrainOptions) -> TrainResult:
    """Train (or resume) a run; returns its folder and figures. Raises PentabotError on bad input."""
    p = _prepare(opts)

    import torch
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.utils import set_random_seed

    from pentabot.training.callbacks import CheckpointCallback, ProgressCallback
    from pentabot.training.curriculum import CurriculumCallback
    from pentabot.training.evaluate import BenchEvalCallback

    torch.set_num_threads(int(p.cfg["torch_threads"]))
    set_random_seed(p.seed)
    total = p.steps_per_phase * len(p.phases)
    n_coils = int(len(p.scenario.coil_centers_m))

    env = _make_env(p)
    try:
        if p.run is None:
            from pentabot.model.estimator import estimator_kind
            from pentabot.model.observation import ObservationBuilder

            meta_extra = {
                "scenario_source": p.scenario_arg,
                "hyperparams_file": p.config_source,
                "seed": p.seed,
                "remap": p.remap,
                "steps_per_phase": p.steps_per_phase,
                "phases": [list(ph) for ph in p.phases],
                "total_steps": total,
                "n_coils": n_coils,
                "obs_layout_version": int(p.cfg["obs_version"]),
                "obs_dim": int(ObservationBuilder(p.scenario, version=int(p.cfg["obs_version"])).obs_dim),
                "control_period_s": float(p.scenario.control_period_s),
                # what the envs' observation came through (BatchSim's make_tracker): the export records it
                "estimator": estimator_kind(p.scenario),
            }
            if p.source is not None:
                meta_extra["finetuned_from"] = (
                    f"{opts.from_run} ({p.source[0].meta.get('total_steps')} steps, {p.source[1]} model)"
                )
            # `pentabot export` gives the policy the load gain it learned with in the loop, else the one
            # its fine-tune source runs with
            adapt = p.cfg["load_adapt"] or (source_load_adapt(str(opts.from_run), p.source[0])
                                            if p.source is not None else None)
            if adapt:
                meta_extra["load_adapt"] = adapt
            run = create_run(opts.runs_dir, str(p.scenario.name), p.algo, opts.name, meta_extra)
            run.write_config(p.cfg)
            if p.source is None:
                model = _new_model(p, env, run.tb_dir)
                if p.cfg["init_policy"]:
                    from pentabot.training.warm_start import actor_from_onnx, resolve_policy

                    log_std = float(p.cfg[p.algo]["log_std_init"]) if p.algo != "ppo" else -3.0
                    actor_from_onnx(model, resolve_policy(p.cfg["init_policy"]), log_std_init=log_std)
                    if hasattr(model, "set_reference_from_actor"):  # SAC's BC term pulls toward this copy
                        model.set_reference_from_actor()
            else:
                model = _load_model(p, p.source[0], env, p.source[1], tb_dir=run.tb_dir)
                _apply_discount(model, p.cfg, p.algo)
                model.num_timesteps = 0  # the fine-tune counts its own steps (its curriculum is the last phase only)
            prior_wall_s = prior_cpu_s = 0.0
        else:
            run = p.run
            model = _load_model(p, run, env)
            state = run.latest_state()
            prior_wall_s = float(state.get("train_wall_s", 0.0))
            prior_cpu_s = float(state.get("train_cpu_s", 0.0))
        start_steps = int(model.num_timesteps)
        remaining = max(total - start_steps, 0)
        if p.run is not None:   # _prepare refused it already where latest/ has a state.json; this, where not
            _refuse_finished(run, total, start_steps)
        run.append_command(opts.argv)
        average = None
        if int(p.cfg["policy_average_steps"]) > 0:
            from pentabot.training.policy_average import PolicyAverage

            average = PolicyAverage(model.policy, int(p.cfg["policy_average_steps"]), int(p.cfg["n_envs"]))
            if p.run is not None and not average.load(run.model_dir("latest")):
                print("resume: latest/ holds no weight average of this actor; it starts from the current weights")
        save = _saver(model, average)

        progress = ProgressCallback(
            run, total, p.steps_per_phase, prior_wall_s, enabled=opts.progress, n_phases=len(p.phases),
            prior_cpu_s=prior_cpu_s,
        )
        evaluator = BenchEvalCallback(
            run,
            p.scenario,
            p.remap,
            p.cfg["eval"],
            save,
            wall_clock=progress.train_wall_s,
            verbose=opts.verbose,
            obs_version=int(p.cfg["obs_version"]),
            on_eval=opts.on_eval,
            load_adapt=run.meta.get("load_adapt"),
            average=average,
        )
        ckpt = CheckpointCallback(run, save, int(p.cfg["checkpoint_every_steps"]), progress)
        from pentabot.training.callbacks import WallBudgetCallback
        from pentabot.training.warm_start import WarmStartCallback

        warm = WarmStartCallback(int(p.cfg["actor_warmup_steps"]), int(p.cfg["domain_ramp_steps"]))
        steps = [
            CurriculumCallback(p.steps_per_phase, p.phases, verbose=opts.verbose),
            warm,
            progress,
            evaluator,
            ckpt,
            WallBudgetCallback(opts.max_wall_s, progress.train_wall_s, prior_wall_s, opts.max_cpu_s,
                               progress.train_cpu_s, prior_cpu_s),
        ]
        if average is not None:
            from pentabot.training.policy_average import PolicyAverageCallback

            steps.insert(0, PolicyAverageCallback(average))  # before the evaluator: it scores this step's average
        if p.algo == "sac" and int(p.cfg["sac"]["q_report_every_steps"]) > 0:
            from pentabot.training.regularized_sac import QCheckCallback

            steps.append(QCheckCallback(run, int(p.cfg["sac"]["q_report_every_steps"])))
        callbacks = CallbackList(steps)
        t0 = time.perf_counter()
        try:
            if remaining > 0:
                with _term_as_interrupt():
                    model.learn(
                        total_timesteps=remaining,
                        callback=callbacks,
                        tb_log_name=p.algo,
                        reset_num_timesteps=False,
                        progress_bar=False,
                    )
        except KeyboardInterrupt:
            ckpt.save_latest(int(model.num_timesteps))
            progress.close()
            print(f"interrupted at step {model.num_timesteps}; continue with: pentabot train --resume {run.path}")
            raise
        wall = time.perf_counter() - t0
        progress.close()
        steps_done = int(model.num_timesteps) - start_steps
        # A final evaluation so even a short run has a best model, then the final and resumable states.
        evaluator.model = model
        evaluator.num_timesteps = int(model.num_timesteps)
        evaluator.evaluate_now()
        save(run.model_dir("final"))
        ckpt.save_latest(int(model.num_timesteps))
        rate = steps_done / wall if wall > 0 and steps_done > 0 else 0.0
        if prior_wall_s > 0 and model.num_timesteps > 0:  # resumed: the whole run's rate, not the last session's
            rate = int(model.num_timesteps) / (prior_wall_s + wall)
        summary = {
            "total_steps": int(model.num_timesteps),
            "train_wall_s": prior_wall_s + wall,
            "train_cpu_s": progress.train_cpu_s(),
            "env_steps_per_s": rate,
            "best_score": evaluator.best_score,
            "stopped_early": evaluator.stop_requested,
            "time_to_paper_2d_accuracy_s": _time_to_paper_accuracy(run) if p.scenario.dim == 2 else None,
            "time_to_paper_accuracy_s": _time_to_paper_accuracy(run, int(p.scenario.dim)),
        }
        (run.path / "summary.json").write_text(json.dumps(summary, indent=2) + "\n", encoding="utf-8")
        return TrainResult(
            run, int(model.num_timesteps), prior_wall_s + wall, rate, evaluator.best_score, evaluator.stop_requested
        )
    finally:
        env.close()


@contextlib.contextmanager
def _term_as_interrupt() -> Iterator[None]:
    """Treat SIGTERM like Ctrl-C while training, so `kill PID` of a background run saves latest/ first.

    (A background job started from a non-interactive shell ignores SIGINT, so TERM is the way to stop it.)
    """
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _time_to_paper_accuracy(run: RunFolder, dim: int = 2) -> float | None:
    """Training wall time (s) of the first evaluation at or under the paper's accuracy on every axis
    (PAPER_2D_REL_ERROR in 2D, PAPER_3D_REL_ERROR in 3D)."""
    import csv

    limits = PAPER_2D_REL_ERROR if dim == 2 else PAPER_3D_REL_ERROR
    p = run.path / "evals.csv"
    if not p.is_file():
        return None
    with open(p, encoding="utf-8") as f:
        for row in csv.DictReader(f):
            try:
                errors = [float(row[f"rel_error_{axis}"]) for axis in "xyz"[: len(limits)]]
            except (KeyError, ValueError):
                continue
            if all(e <= lim for e, lim in zip(errors, limits, strict=True)):
                return float(row.get("train_wall_s", "nan"))
    return None
