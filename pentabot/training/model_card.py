"""Model cards for shipped policies (policies/<name>.md): how the policy was made and what the control bench measures.

The bench section is the verbatim output of `pentabot bench control --controller <policy>`,
run by `write_model_card`, so anyone can rerun the printed command and compare; where the
`pentabot bench robust` benchmark exists, its robustness matrix follows (for a fine-tuned run,
on the scenario it was tuned on), so a policy's card always carries the matrix it was shipped with.
"""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from pentabot.model.controllers.onnx_policy import LOAD_ADAPT_KEY
from pentabot.training.run_folder import open_run

# How the algorithms are written in prose (their config names are lower case).
ALGO_NAMES = {"ppo": "PPO", "sac": "SAC", "tqc": "TQC", "crossq": "CrossQ"}


def bench_command(scenario: str, onnx_path: Path, extra: list[str] | None = None) -> list[str]:
    """The `pentabot bench control` command line for a policy (as a user types it)."""
    return ["pentabot", "bench", "control", "--scenario", scenario, "--controller", str(onnx_path), *(extra or [])]


def robust_command(scenario: str, onnx_path: Path, extra: list[str] | None = None) -> list[str]:
    """The `pentabot bench robust` command line for a policy."""
    return ["pentabot", "bench", "robust", "--scenario", scenario, "--controller", str(onnx_path), *(extra or [])]


def robust_bench_available() -> bool:
    """Whether this build has `pentabot bench robust`."""
    import importlib.util

    return importlib.util.find_spec("pentabot.bench.robust") is not None


def run_bench_command(argv: list[str], timeout_s: float = 900.0) -> str:
    """Run a `pentabot ...` command line in this Python and return what it printed."""
    proc = subprocess.run(
        [sys.executable, "-m", "pentabot.cli", *argv[1:]], capture_output=True, text=True, timeout=timeout_s
    )
    text = proc.stdout.strip()
    if proc.returncode != 0:
        text += f"\n[exit {proc.returncode}] {proc.stderr.strip()[-2000:]}"
    return text


def _fmt_s(seconds: float | None) -> str:
    if seconds is None:
        return "not reached"
    return f"{seconds:.0f} s ({seconds / 60:.1f} min)"


def _average_words(best: dict[str, Any], config: dict[str, Any]) -> str:
    """', the actor's weight average over N env steps' when best/ holds the average (policy_average.py)."""
    if best.get("weights") != "average":
        return ""
    return f", the actor's weight average over the last {int(config.get('policy_average_steps', 0)):,} env steps"


def card_text(
    run_path: Path,
    onnx_path: Path,
    benches: list[tuple[list[str], str]],
    notes: str = "",
    robust: list[tuple[list[str], str]] | None = None,
    intervals: dict[str, Any] | None = None,
) -> str:
    """The markdown of a model card; `intervals` (reproduce.bench_interval) go into its Reproduce section."""
    from pentabot.training.export import read_metadata

    run = open_run(run_path, check_versions=False)
    meta = run.meta
    summary: dict[str, Any] = {}
    state = run.latest_state()
    if (run.path / "summary.json").is_file():
        summary = json.loads((run.path / "summary.json").read_text())
    elif state:  # stopped (kill, Ctrl-C) before its summary: what latest/ recorded
        steps, wall = int(state.get("num_timesteps", 0)), float(state.get("train_wall_s", 0.0))
        summary = {"total_steps": steps, "train_wall_s": wall, "env_steps_per_s": steps / wall if wall > 0 else 0.0}
    best: dict[str, Any] = {}
    if (run.path / "best" / "best.json").is_file():
        best = json.loads((run.path / "best" / "best.json").read_text())
    commands = (run.path / "command.txt").read_text().strip() if (run.path / "command.txt").is_file() else ""
    config = run.config_path.read_text().strip() if run.config_path.is_file() else ""
    onnx_meta = read_metadata(onnx_path)
    kind = onnx_meta.get("pentabot.run", "").rpartition("/")[2] or "best"   # which saved model was exported
    library = "sb3-contrib" if meta["algo"] in ("tqc", "crossq") else "stable-baselines3"
    run_cfg = run.config() if run.config_path.is_file() else {}
    warm = _warm_start(run_cfg, meta.get('finetuned_from')) if run_cfg else 'unknown'
    lines = [
        f"# {onnx_path.name}: {ALGO_NAMES.get(meta['algo'], meta['algo'])} policy for scenario `{meta['scenario']}`",
        "",
        f"Made {time.strftime('%Y-%m-%d')} by `pentabot train` + `pentabot export` from run `{run.path.name}`.",
        "",
        "## How it was trained",
        "",
        "| | |",
        "|---|---|",
        f"| scenario | `{meta['scenario']}` (obs layout version {meta['obs_layout_version']}) |",
        f"| algorithm | {ALGO_NAMES.get(meta['algo'], meta['algo'])} ({library}) |",
        f"| warm start | {warm} |",
        f"| action remapping | {'on' if meta.get('remap', True) else 'off'} |",
        f"| observed through | {_estimator_line(meta.get('estimator'))} |",
        f"| seed | {meta.get('seed')} |",
        f"| curriculum | (sigma_p, sigma_v) = {', '.join(str(tuple(p)) for p in meta.get('phases', []))}, "
        f"{meta.get('steps_per_phase')} steps per phase (sigma_p: error / workspace extent; sigma_v: mm/s) |",
        f"| env steps trained | {summary.get('total_steps', onnx_meta.get('pentabot.steps'))} |",
        f"| best model | step {best.get('step')}{_average_words(best, run_cfg)} (bench score "
        f"{best.get('score', float('nan')):.4f} on the training-time evaluation) |",
        *([f"| exported model | {kind} (step {onnx_meta.get('pentabot.steps')}), not the best |"]
          if kind != "best" else []),
        f"| wall time | {_fmt_s(summary.get('train_wall_s'))} |",
        f"| training speed | {summary.get('env_steps_per_s', 0.0):,.0f} env steps/s (whole loop: simulation + "
        "learning) |",
        f"| time to the paper's 2D accuracy (0.05 x, 0.0608 y) | "
        f"{_fmt_s(summary.get('time_to_paper_2d_accuracy_s')) if meta['scenario'] == '2d' else 'n/a'} |",
        f"| time to the paper's accuracy per axis (2D figures; 3D: 0.05 x, y, 0.0608 z) | "
        f"{_fmt_s(summary.get('time_to_paper_accuracy_s')) if 'time_to_paper_accuracy_s' in summary else 'n/a'} |",
        f"| machine | {meta.get('machine')} |",
        f"| git revision | `{meta.get('git_rev')}` |",
        f"| package version | {meta.get('pentabot_version')} |",
        "",
        "Command(s):",
        "",
        "```",
        commands,
        f"pentabot export {run.path} --out {onnx_path}" + (f" --model {kind}" if kind != "best" else "")
        + (f" --load-adapt '{onnx_meta[LOAD_ADAPT_KEY]}'" if onnx_meta.get(LOAD_ADAPT_KEY) else ""),
        "```",
        "",
        "Resolved hyperparameters (`config.yaml` of the run):",
        "",
        "```yaml",
        config,
        "```",
        "",
        "ONNX metadata:",
        "",
        "```",
        *[f"{k} = {v}" for k, v in onnx_meta.items()],
        "```",
        "",
    ]
    train_lines = [line.split("  ", 1)[-1] for line in commands.splitlines() if " train " in f" {line} "]
    if train_lines:
        from pentabot.training.reproduce import reproduce_section

        lines += reproduce_section(
            onnx_path.name,
            shlex.split(train_lines[0]),
            str(meta.get("git_rev")),
            meta.get("git_dirty"),
            summary.get("train_wall_s"),
            card_scenario(meta),
            intervals or {},
        )
    lines += ["## Bench results", ""]
    for argv, output in benches:
        lines += ["```", "$ " + " ".join(argv), output, "```", ""]
    if robust:
        lines += [
            "## Robustness matrix",
            "",
            "Each condition changes the plant or the camera; the policy keeps what it was trained with.",
            "",
        ]
        for argv, output in robust:
            lines += ["```", "$ " + " ".join(argv), output, "```", ""]
    if meta.get("finetuned_from"):
        lines.insert(4, f"Fine-tuned from `{meta['finetuned_from']}` on scenario `{meta.get('scenario_source')}`.\n")
    if notes:
        lines += ["## Notes", "", notes.strip(), ""]
    return "\n".join(lines)


def _estimator_line(kind: str | None) -> str:
    """The card's line on the estimator the envs observed through (run meta.json "estimator")."""
    if kind == "tracker":
        return "the host's gated tracker (BallTracker); the bench and the host feed the policy through it"
    if kind == "raw":
        return "raw detections and finite-difference velocity (camera.tracker = false); so do the bench and the host"
    return "not recorded (raw detections: the envs had no tracker then); runs with the scenario's camera.tracker"


def _warm_start(cfg: dict[str, Any], finetuned_from: str | None = None) -> str:
    """The card's line on the warm start: none (from scratch), the run a fine-tune continued, or the
    policy whose actor was copied in."""
    if finetuned_from:
        warm = f"the whole model of `{finetuned_from}` (a fine-tune, `--from`)"
        if cfg.get("actor_warmup_steps"):
            warm += f"; actor frozen for the first {cfg['actor_warmup_steps']} env steps while the critic relearned"
        return warm
    if not cfg.get("init_policy"):
        return "none (trained from scratch)"
    warm = f"actor copied from `{cfg['init_policy']}`"
    if cfg.get("actor_warmup_steps"):
        warm += f", frozen for the first {cfg['actor_warmup_steps']} env steps while the critic learned"
    sac = cfg.get("sac") or {}
    if sac.get("critic_warmup_gradient_steps"):
        warm += f" ({sac['critic_warmup_gradient_steps']} critic-only gradient steps per update)"
    if sac.get("bc_weight_start"):
        warm += (
            f"; then SAC with a behaviour-cloning pull toward the copy (TD3+BC-style), weight "
            f"{sac['bc_weight_start']:g} -> {sac.get('bc_weight_end', 0.0):g} over {sac.get('bc_decay_steps', 0)} "
            "env steps"
        )
    return warm


def card_scenario(meta: dict[str, Any]) -> str:
    """What to pass as --scenario for a run's benches: its name, or its file for a scenario file (a rig,
    or the built-in rig at another control period or camera rate, such as training/scenarios/2d_1ms.toml)."""
    from pentabot.model.scenario import BUILTIN_SCENARIOS, load_scenario, same_timing

    name, source = str(meta["scenario"]), str(meta.get("scenario_source", meta["scenario"]))
    if source == name:
        return name
    if name in BUILTIN_SCENARIOS:
        builtin, trained = load_scenario(name), load_scenario(source)
        if same_timing(builtin.control_period_s, trained.control_period_s) and \
                same_timing(builtin.camera.fps, trained.camera.fps):
            return name
    return source


def write_model_card(
    run_path: str | Path,
    onnx_path: str | Path,
    card_path: str | Path,
    bench_extra: list[list[str]] | None = None,
    notes: str = "",
    robust: bool = True,
    robust_extra: list[str] | None = None,
) -> Path:
    """Run the bench (and, where it exists and `robust`, the robustness bench) on the policy; write its card."""
    run = open_run(run_path, check_versions=False)
    onnx_path = Path(onnx_path)
    runs = []
    base = card_scenario(run.meta)
    scenarios = [base]
    from pentabot.model.scenario import load_scenario, same_timing

    # the paper's generalization test: the 2D policy carries a payload it never saw (at the transport's
    # period: a policy trained at another one is refused there)
    if run.meta["scenario"] == "2d" and same_timing(load_scenario("transport").control_period_s,
                                                    load_scenario(base).control_period_s):
        scenarios.append("transport")
    for scenario in scenarios:
        for extra in bench_extra or [[]]:
            argv = bench_command(scenario, onnx_path, extra)
            runs.append((argv, run_bench_command(argv)))
    matrix = []
    if robust and robust_bench_available():
        argv = robust_command(base, onnx_path, robust_extra)
        matrix.append((argv, run_bench_command(argv, timeout_s=7200.0)))
    from pentabot.training.reproduce import bench_interval

    intervals = bench_interval(onnx_path, base)
    out = Path(card_path)
    out.write_text(card_text(run.path, onnx_path, runs, notes, matrix, intervals), encoding="utf-8")
    return out
