"""A sweep's results: one table (CSV + markdown) and one figure.

Per configuration, every bench metric (and the training figures) as the mean and the 95 %
Student t-interval over the training seeds (pentabot.model.stats); a trial's value is its mean
over the bench seeds. Early-stopped trials are counted, not averaged in. A baseline row
(pid, model) has no training seed: its interval is over the bench seeds.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

from pentabot.model.stats import Interval, t_interval, welch_interval
from pentabot.sweep.config import Sweep

# metric suffix -> (column title, format, scale)
FORMATS: dict[str, tuple[str, str, float]] = {
    "rel_error_mean": ("rel. err (mean of axes)", ".4f", 1.0),
    "rel_error_x": ("rel. err x", ".4f", 1.0),
    "rel_error_y": ("rel. err y", ".4f", 1.0),
    "rel_error_z": ("rel. err z", ".4f", 1.0),
    "mean_speed_mm_s": ("speed mm/s", ".1f", 1.0),
    "median_settle_s": ("settle s", ".2f", 1.0),
    "mean_overshoot": ("overshoot %", ".1f", 100.0),
    "success_rate": ("success", ".2f", 1.0),
    "time_in_band": ("in 5% band %", ".1f", 100.0),
    "contact_steps": ("wall contacts", ".0f", 1.0),
    "success": ("success", ".2f", 1.0),
    "rel_error": ("rel. err", ".4f", 1.0),
    "contacts": ("wall contacts", ".0f", 1.0),
    "best_score": ("best eval score", ".4f", 1.0),
    "total_steps": ("env steps", ".0f", 1.0),
    "train_wall_s": ("train wall s", ".0f", 1.0),
}
TRAIN_METRICS = ("best_score", "total_steps", "train_wall_s")
# the metrics the differences table compares (per bench scenario), and which way is better
DIFF_METRICS = {"rel_error_mean": "lower", "success_rate": "higher", "time_in_band": "higher", "contact_steps": "lower"}
MAX_DIFF_CONFIGS = 6  # pairs grow as n^2: beyond this the differences table is left out


def _trial_value(values: list[float]) -> float:
    xs = [v for v in values if math.isfinite(v)]
    return sum(xs) / len(xs) if xs else math.nan


def summarize(sweep: Sweep, records: list[dict[str, Any]], baselines: dict[str, dict[str, list[float]]]) -> list[dict]:
    """Rows of the table: label, kind, counts and metric -> Interval."""
    rows: list[dict[str, Any]] = []
    for conf in sweep.configurations:
        mine = [r for r in records if r.get("key") == conf.key]
        done = [r for r in mine if r["status"] == "finished"]
        metrics: dict[str, Interval] = {}
        names = sorted({k for r in done for k in r.get("metrics", {})}, key=_metric_order)
        for name in names:
            metrics[name] = t_interval(_trial_value(r["metrics"][name]) for r in done if name in r["metrics"])
        for name in TRAIN_METRICS:
            metrics[f"train.{name}"] = t_interval(float(r[name]) for r in done)
        rows.append({
            "label": conf.label,
            "kind": "policy",
            "seeds": len(sweep.seeds),
            "finished": len(done),
            "stopped": sum(1 for r in mine if r["status"] == "stopped"),
            "metrics": metrics,
        })
    for name, figures in baselines.items():
        rows.append({
            "label": {"pid": "PID", "model": "model-based"}.get(name, name),
            "kind": "baseline",
            "seeds": len(sweep.bench["seeds"]),
            "finished": len(sweep.bench["seeds"]),
            "stopped": 0,
            "metrics": {k: t_interval(v) for k, v in sorted(figures.items(), key=lambda kv: _metric_order(kv[0]))},
        })
    return rows


def _metric_order(name: str) -> tuple[int, str, int]:
    head, _, tail = name.rpartition(".")
    keys = list(FORMATS)
    return (1 if head.startswith("robust") else 0, head, keys.index(tail) if tail in keys else len(keys))


def write_csv(path: Path, rows: list[dict[str, Any]]) -> Path:
    """One line per configuration: counts, then mean, lo, hi, n of every metric."""
    names: list[str] = []
    for row in rows:
        names += [m for m in row["metrics"] if m not in names]
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["configuration", "kind", "seeds", "finished", "stopped"]
                   + [f"{m}.{s}" for m in names for s in ("mean", "lo95", "hi95", "n")])
        for row in rows:
            line: list[Any] = [row["label"], row["kind"], row["seeds"], row["finished"], row["stopped"]]
            for m in names:
                iv = row["metrics"].get(m)
                line += ["", "", "", 0] if iv is None else [f"{iv.mean:.6g}", f"{iv.lo:.6g}", f"{iv.hi:.6g}", iv.n]
            w.writerow(line)
    return path


def markdown(sweep: Sweep, rows: list[dict[str, Any]]) -> str:
    """One markdown table per bench scenario (and the robust conditions and training figures)."""
    groups: dict[str, list[str]] = {}
    for row in rows:
        for m in row["metrics"]:
            head, _, _ = m.rpartition(".")
            if m not in groups.setdefault(head, []):
                groups[head].append(m)
    algos = " and ".join(a.upper() for a in sweep.algos)
    lines = [
        f"Sweep `{sweep.name}` ({sweep.path}): {algos} on `{sweep.scenario}`, {sweep.budget} per "
        f"trial, seeds {sweep.seeds}; bench: {sweep.bench['switches']} switches x {sweep.bench['dwell_s']:g} s, "
        f"bench seeds {sweep.bench['seeds']}, the {sweep.bench['model']} model of each run as exported to ONNX.",
        "",
        "Cells: mean [95 % interval] over the training seeds (Student t; a baseline's over the bench seeds); "
        "a trial's value is its mean over the bench seeds; early-stopped trials are counted, not averaged.",
        "",
    ]
    for head, names in groups.items():
        names = sorted(names, key=_metric_order)
        title = {"train": "training"}.get(head, head)
        lines += [f"**{title}**", ""]
        cols = [FORMATS.get(m.rpartition(".")[2], (m.rpartition(".")[2], ".4g", 1.0)) for m in names]
        lines.append("| configuration | n | " + " | ".join(c[0] for c in cols) + " |")
        lines.append("|---|---|" + "---|" * len(cols))
        for row in rows:
            if not any(m in row["metrics"] for m in names):
                continue
            count = f"{row['finished']}/{row['seeds']}" + (f" ({row['stopped']} stopped)" if row["stopped"] else "")
            cells = []
            for m, (_, spec, scale) in zip(names, cols, strict=True):
                iv = row["metrics"].get(m)
                cells.append("" if iv is None else iv.format(spec, scale))
            lines.append(f"| {row['label']} | {count} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def plot(path: Path, sweep: Sweep, rows: list[dict[str, Any]], records: list[dict[str, Any]]) -> Path:
    """Bench figures per configuration (mean, interval, each seed) and the training-time evaluation curves."""
    from pentabot.extras import pyplot

    plt = pyplot("the sweep figure")
    sc = sweep.bench_scenarios[0]
    panels = [(f"{sc}.{m}", sc) for m in ("rel_error_mean", "success_rate", "time_in_band", "contact_steps")]
    # the robustness cells' time in band, one panel each: where configurations differ that the nominal bench hides
    panels += [(f"robust.{c}.time_in_band", c) for c in sweep.robust["conditions"]]
    n_axes = len(panels) + 1
    ncols = min(n_axes, 5)
    nrows = -(-n_axes // ncols)
    fig, grid = plt.subplots(nrows, ncols, figsize=(4.0 * ncols, 4.2 * nrows), squeeze=False)
    axes = list(grid.ravel())
    for extra in axes[n_axes:]:
        extra.set_visible(False)
    axes = axes[:n_axes]
    labels = [r["label"] for r in rows]
    for ax, (metric, heading) in zip(axes[: len(panels)], panels, strict=True):
        title, _, scale = FORMATS[metric.rpartition(".")[2]]
        for i, row in enumerate(rows):
            iv = row["metrics"].get(metric)
            if iv is None or iv.n == 0:
                continue
            color = "tab:gray" if row["kind"] == "baseline" else f"C{i % 10}"
            err = [[(iv.mean - iv.lo) * scale], [(iv.hi - iv.mean) * scale]] if iv.n > 1 else None
            ax.errorbar([i], [iv.mean * scale], yerr=err, fmt="o", color=color, capsize=5, ms=7)
            seeds = _per_seed(row, metric, records, sweep)
            ax.plot([i + 0.15] * len(seeds), [v * scale for v in seeds], ".", color=color, alpha=0.5)
        ax.set_xticks(range(len(labels)))
        ax.set_xticklabels(labels, rotation=30, ha="right", fontsize=8)
        ax.set_title(f"{heading}: {title}", fontsize=10)
        ax.grid(alpha=0.3)
    ax = axes[-1]
    for i, conf in enumerate(sweep.configurations):
        for r in records:
            if r.get("key") != conf.key:
                continue
            steps, scores = _evals(Path(r["run"]))
            ls = ":" if r["status"] == "stopped" else "-"
            ax.plot(steps, scores, ls, color=f"C{i % 10}", alpha=0.7, label=conf.label if r["seed"] == conf_first(
                records, conf.key) else None)
    ax.set_xlabel("env steps")
    ax.set_ylabel("training-time eval score (lower is better)")
    ax.set_title("training evaluations (dotted: stopped early)", fontsize=10)
    ax.grid(alpha=0.3)
    if sweep.configurations:
        ax.legend(fontsize=7)
    fig.suptitle(f"sweep {sweep.name}: mean and 95 % t-interval over seeds (dots: seeds)", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def conf_first(records: list[dict[str, Any]], key: str) -> int | None:
    """The first seed of a configuration among the records (labels the curve legend once)."""
    seeds = [int(r["seed"]) for r in records if r.get("key") == key]
    return min(seeds) if seeds else None


def _per_seed(row: dict[str, Any], metric: str, records: list[dict[str, Any]], sweep: Sweep) -> list[float]:
    if row["kind"] == "baseline":
        return []
    key = next((c.key for c in sweep.configurations if c.label == row["label"]), None)
    return [
        v for r in records
        if r.get("key") == key and r["status"] == "finished" and metric in r.get("metrics", {})
        if math.isfinite(v := _trial_value(r["metrics"][metric]))
    ]


def _evals(run: Path) -> tuple[list[int], list[float]]:
    f = run / "evals.csv"
    if not f.is_file():
        return [], []
    with open(f, encoding="utf-8") as fh:
        rows = [r for r in csv.DictReader(fh) if r.get("score")]
    return [int(r["step"]) for r in rows], [float(r["score"]) for r in rows]


def _samples(sweep: Sweep, records: list[dict[str, Any]], baselines: dict[str, dict[str, list[float]]]
             ) -> list[tuple[str, str, dict[str, list[float]]]]:
    """(label, kind, metric -> one value per seed) of every configuration and baseline."""
    out: list[tuple[str, str, dict[str, list[float]]]] = []
    for conf in sweep.configurations:
        done = [r for r in records if r.get("key") == conf.key and r["status"] == "finished"]
        names = {k for r in done for k in r.get("metrics", {})}
        out.append((conf.label, "policy",
                    {m: [_trial_value(r["metrics"][m]) for r in done if m in r["metrics"]] for m in names}))
    for name, figures in baselines.items():
        out.append(({"pid": "PID", "model": "model-based"}.get(name, name), "baseline", figures))
    return out


def differences(sweep: Sweep, records: list[dict[str, Any]], baselines: dict[str, dict[str, list[float]]]) -> str:
    """Markdown: for each pair (configuration vs configuration, configuration vs baseline) the difference of the
    means of the main metrics with its 95 % Welch interval, and whether the interval excludes 0."""
    groups = _samples(sweep, records, baselines)
    if len(groups) > MAX_DIFF_CONFIGS or len(groups) < 2:
        return ""
    pairs = [(a, b) for i, a in enumerate(groups) for b in groups[i + 1 :] if a[1] == "policy"]
    lines = [
        "Differences A - B of the means, [95 % Welch t-interval]; **bold**: the interval excludes 0 (a difference "
        "at the 95 % level), else the seeds cannot tell A and B apart. A policy's spread is over its training "
        "seeds, a baseline's over the bench seeds (one bench seed: the baseline is a fixed reference value).",
        "",
    ]
    for sc in sweep.bench_scenarios:
        metrics = [m for m in DIFF_METRICS if any(f"{sc}.{m}" in g[2] for g in groups)]
        if not metrics:
            continue
        cols = [FORMATS[m] for m in metrics]
        lines += [f"**{sc}: differences**", "",
                  "| A | B | " + " | ".join(f"{c[0]} ({DIFF_METRICS[m]} is better)" for c, m in
                                            zip(cols, metrics, strict=True)) + " |",
                  "|---|---|" + "---|" * len(metrics)]
        for (la, _, ma), (lb, _, mb) in pairs:
            cells = []
            for m, (_, spec, scale) in zip(metrics, cols, strict=True):
                key = f"{sc}.{m}"
                iv = welch_interval(ma.get(key, []), mb.get(key, []))
                if iv.n == 0 or not math.isfinite(iv.lo):
                    cells.append(iv.format(spec, scale) if iv.n else "n/a")
                    continue
                text = f"{iv.mean * scale:+{spec}} [{iv.lo * scale:+{spec}}, {iv.hi * scale:+{spec}}]"
                cells.append(f"**{text}**" if iv.lo > 0 or iv.hi < 0 else text)
            lines.append(f"| {la} | {lb} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def write_outputs(
    sweep: Sweep, out: Path, records: list[dict[str, Any]], baselines: dict[str, dict[str, list[float]]]
) -> list[Path]:
    """table.csv, table.md and figure.png in the sweep folder."""
    rows = summarize(sweep, records, baselines)
    written = [write_csv(out / "table.csv", rows)]
    md = out / "table.md"
    diff = differences(sweep, records, baselines)
    md.write_text(markdown(sweep, rows) + ("\n" + diff if diff else ""), encoding="utf-8")
    written.append(md)
    from pentabot.extras import MissingExtraError

    try:
        written.append(plot(out / "figure.png", sweep, rows, records))
    except MissingExtraError as exc:  # the table is the result; the figure needs the plot extra
        print(f"no figure: {exc}")
    return written
