"""Reproducing a shipped policy from its model card: the training config as a file, the exact
`pentabot train` command that uses it, the code revision, and the bench interval to compare with.

A card (pentabot/policies/<name>.md, written by model_card.py) embeds the run's resolved
hyperparameters and its command lines; `card_config` writes that YAML out so that
`pentabot train --config <it>` trains the same settings, and `reproduce_command` is the command
line to run. `bench_interval` scores a policy with `pentabot bench control` over several bench
seeds (mean and 95 % t-interval): a retrained policy benched on the same seeds should fall in it.
"""

from __future__ import annotations

import re
import shlex
from pathlib import Path
from typing import Any

from pentabot.errors import UsageError

REPRODUCE_HEADING = "## Reproduce"
BENCH_SEEDS = (0, 1, 2, 3, 4)
# the metrics of the interval table: BenchResult.summary() key -> (title, format, scale)
INTERVAL_METRICS = {
    "rel_error_x": ("rel. err x", ".4f", 1.0),
    "rel_error_y": ("rel. err y", ".4f", 1.0),
    "rel_error_z": ("rel. err z", ".4f", 1.0),
    "mean_speed_mm_s": ("speed mm/s", ".1f", 1.0),
    "success_rate": ("success", ".2f", 1.0),
    "time_in_band": ("in 5% band %", ".1f", 100.0),
    "contact_steps": ("wall contacts", ".0f", 1.0),
}


def find_card(policy: str | Path) -> Path:
    """A policy's card: a shipped name (pentabot2d_ppo), its .onnx or its .md."""
    from pentabot.policies import POLICY_DIR

    p = Path(policy)
    for candidate in (p.with_suffix(".md"), POLICY_DIR / f"{p.stem}.md"):
        if candidate.is_file():
            return candidate
    have = ", ".join(sorted(f.stem for f in POLICY_DIR.glob("*.md")))
    raise UsageError(f"no model card for {policy} (shipped policies with cards: {have})")


def _block_after(text: str, marker: str, lang: str = "") -> str:
    """The first fenced block after the line starting with `marker`."""
    at = text.find(marker)
    if at < 0:
        return ""
    m = re.compile(r"^```" + re.escape(lang) + r"\n(.*?)^```", re.S | re.M).search(text, at)
    return m.group(1) if m else ""


def card_config(card: str | Path) -> str:
    """The resolved hyperparameters a card embeds (the run's config.yaml) as YAML text."""
    text = Path(card).read_text(encoding="utf-8")
    block = _block_after(text, "Resolved hyperparameters", "yaml")
    if not block.strip():
        raise UsageError(f"{card}: no 'Resolved hyperparameters' YAML block; the card predates them")
    return block


def card_train_command(card: str | Path) -> list[str]:
    """The `pentabot train` command line that made the run (the first one; later ones resumed it)."""
    text = Path(card).read_text(encoding="utf-8")
    for line in _block_after(text, "Command(s):").splitlines():
        words = shlex.split(line)
        if "pentabot" in words and words[words.index("pentabot") + 1 : words.index("pentabot") + 2] == ["train"]:
            return words[words.index("pentabot") :]
    raise UsageError(f"{card}: no `pentabot train` line in its Command(s) block")


def reproduce_command(train_argv: list[str], config_file: str | Path) -> list[str]:
    """The recorded train command with `--config` pointing at the card's config (a --from fine-tune keeps its
    source's settings, so it is returned unchanged)."""
    argv = list(train_argv)
    if "--from" in argv or "--resume" in argv:
        return argv
    if "--config" in argv:
        i = argv.index("--config")
        del argv[i : i + 2]
    return [*argv, "--config", str(config_file)]


def write_card_config(policy: str | Path, out: str | Path | None = None) -> tuple[Path, list[str]]:
    """Write a policy card's training config to `out` (default <policy>.yaml here), checked as `pentabot train`
    checks it; return the file and the command that reproduces the policy with it."""
    from pentabot.training.hyperparams import validate_hyperparams

    import yaml

    card = find_card(policy)
    text = card_config(card)
    data = yaml.safe_load(text)
    validate_hyperparams(data, str(data.get("algo", "")), where=f"{card} (its resolved hyperparameters)")
    path = Path(out) if out else Path(f"{card.stem}.yaml")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(f"# training config of {card.name} (its run's config.yaml)\n{text}", encoding="utf-8")
    return path, reproduce_command(card_train_command(card), path)


def bench_interval(onnx: str | Path, scenario: str, seeds: tuple[int, ...] = BENCH_SEEDS) -> dict[str, Any]:
    """`pentabot bench control` of the policy at each seed: metric -> Interval (mean, 95 % t-interval)."""
    from pentabot.model.stats import t_interval
    from pentabot.sim.closed_loop import run_bench

    per: dict[str, list[float]] = {}
    for seed in seeds:
        for key, value in run_bench(scenario, str(onnx), seed=int(seed)).summary().items():
            per.setdefault(key, []).append(float(value))
    return {k: t_interval(v) for k, v in per.items() if k in INTERVAL_METRICS}


def reproduce_section(
    card_name: str,
    train_argv: list[str],
    git_rev: str,
    git_dirty: bool | None,
    wall_s: float | None,
    scenario: str,
    intervals: dict[str, Any],
    seeds: tuple[int, ...] = BENCH_SEEDS,
) -> list[str]:
    """The markdown lines of a card's Reproduce section."""
    stem = Path(card_name).stem
    cfg = f"{stem}.yaml"
    argv = reproduce_command(train_argv, cfg)
    if git_dirty is None:
        code = (f"`{git_rev}` (the HEAD the run started from; whether the training code had uncommitted changes "
                "was not recorded for this run)")
    elif git_dirty:
        code = f"`{git_rev}` plus the uncommitted changes in the run folder's code.diff"
    else:
        code = f"`{git_rev}` (clean: the commit contains the training code)"
    lines = [
        REPRODUCE_HEADING,
        "",
        f"- code: {code}; `git checkout {git_rev[:12]}` first to train with that code.",
        f"- config: `pentabot card config {stem} --out {cfg}` writes the resolved hyperparameters above to "
        f"`{cfg}`, a file `pentabot train --config` takes.",
        "- command:",
        "",
        "```",
        shlex.join(argv),
        "```",
        "",
    ]
    if "--from" in argv:
        whose = ("the fine-tune's own (`--config`, on the source's network shapes)" if "--config" in argv
                 else "the source's, which `--from` keeps")
        lines += [
            "  This policy is a fine-tune (`--from`): the source run must exist first (its own card or run folder); "
            f"its config above is {whose}.",
            "",
        ]
    if wall_s is not None:
        lines += [f"- wall time of the original: {wall_s:.0f} s ({wall_s / 60:.1f} min) on the machine above.", ""]
    if intervals:
        keys = [k for k in INTERVAL_METRICS if k in intervals]
        lines += [
            f"Bench interval: `pentabot bench control --scenario {scenario} --controller {card_name} --seed S` for "
            f"S = {', '.join(map(str, seeds))}; mean [95 % Student t-interval over the bench seeds]. A reproduction "
            "benched on the same seeds should fall inside (training itself is seeded; only thread timing and the "
            "library versions can move it).",
            "",
            "| " + " | ".join(INTERVAL_METRICS[k][0] for k in keys) + " |",
            "|" + "---|" * len(keys),
            "| " + " | ".join(intervals[k].format(INTERVAL_METRICS[k][1], INTERVAL_METRICS[k][2]) for k in keys)
            + " |",
            "",
        ]
    return lines


def update_card(policy: str | Path, with_interval: bool = True) -> Path:
    """Add (or replace) the Reproduce section of a shipped policy's card, from what the card and, where one is
    shipped, the run archive record; the card's bench sections are kept as they were measured."""
    import json

    from pentabot.policies import POLICY_DIR

    card = find_card(policy)
    text = card.read_text(encoding="utf-8")
    onnx = card.with_suffix(".onnx")
    if not onnx.is_file():
        raise UsageError(f"{card}: its policy {onnx} is missing")
    from pentabot.training.export import read_metadata

    meta_onnx = read_metadata(onnx)
    git_rev = str(meta_onnx.get("pentabot.git_rev", "unknown"))
    git_dirty: bool | None = None
    wall_s: float | None = None
    archive = POLICY_DIR / "runs" / f"{card.stem}.zip"
    if archive.is_file():
        import zipfile

        with zipfile.ZipFile(archive) as z:
            names = set(z.namelist())
            meta = json.loads(z.read("meta.json")) if "meta.json" in names else {}
            summary = json.loads(z.read("summary.json")) if "summary.json" in names else {}
        git_rev = str(meta.get("git_rev", git_rev))
        git_dirty = meta.get("git_dirty")
        wall_s = summary.get("train_wall_s")
    if wall_s is None:
        m = re.search(r"^\| wall time \| (\d+) s", text, re.M)
        wall_s = float(m.group(1)) if m else None
    scenario = str(meta_onnx.get("pentabot.scenario", "2d"))
    intervals = bench_interval(onnx, scenario) if with_interval else {}
    section = reproduce_section(
        f"{card.stem}.onnx", card_train_command(card), git_rev, git_dirty, wall_s, scenario, intervals
    )
    card.write_text(insert_section(text, section), encoding="utf-8")
    return card


def insert_section(text: str, section: list[str]) -> str:
    """The card with its Reproduce section replaced, or inserted before the bench results."""
    block = "\n".join(section).rstrip() + "\n\n"
    start = text.find(REPRODUCE_HEADING + "\n")
    if start >= 0:
        end = text.find("\n## ", start + len(REPRODUCE_HEADING))
        return text[:start] + block + (text[end + 1 :] if end >= 0 else "")
    at = text.find("## Bench results")
    return text[:at] + block + text[at:] if at >= 0 else text.rstrip() + "\n\n" + block
