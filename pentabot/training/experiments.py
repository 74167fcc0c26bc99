"""The paper's experiments (SPEC section 6) in one call.

Controller comparison, transport, 3D, training comparisons, robustness.

`run_experiments(...)` writes out_dir/report.md with tables and PNG figures:
  1. 2D multi-target, 2D transport (1 g payload never seen in training) and 3D multi-target:
     the shipped policies against both classical baselines (PID, model-based) on the same bench.
  2. Training comparisons read from run folders (evals.csv): PPO vs SAC in 3D, remapping on vs off,
     learning curves against env steps and wall time, time to the paper's 2D accuracy.
  3. Robustness: the plant is perturbed (camera noise, latency, coil R and L, k off by +-20%, oil
     viscosity) while every controller keeps its nominal model / training.
Every number comes from `pentabot.sim.closed_loop.run_bench`, so `pentabot bench control`
reproduces any row.
"""

from __future__ import annotations

import csv
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from collections.abc import Sequence
from typing import Any

import numpy as np

from pentabot.errors import UsageError

AXES = ("x", "y", "z")
PAPER_2D = {"rel_error": (0.05, 0.0608), "speed_mm_s": 62.0}
PAPER_3D_SPEED_MM_S = 96.0


@dataclass
class Row:
    """One bench run in a table."""

    scenario: str
    controller: str
    setting: str
    figures: dict[str, float]


def _controllers(
    policies: list[Path], scenario: Any, baselines: tuple[str, ...] = ("pid", "model"), suffix: str = ""
) -> list[tuple[str, Any]]:
    """(label, controller) for the policies (the main one first) and the baselines.

    All are built for `scenario` (their model of the rig).
    """
    from pentabot.model.controllers.factory import make_controller

    names = {"pid": "PID", "model": "model-based"}
    out: list[tuple[str, Any]] = []
    for policy in policies:
        out.append((f"policy ({policy.name})", make_controller(str(policy), scenario)))
    for b in baselines:
        out.append((names[b] + suffix, make_controller(b, scenario)))
    return out


def _tag(label: str) -> str:
    """A file-name-safe tag of a controller label."""
    if label.startswith("policy"):
        label = "policy_" + label[len("policy (") : -len(".onnx)")]
    return "".join(c if c.isalnum() else "_" for c in label).strip("_")


def _bench(scenario: Any, controller: Any, seed: int, switches: int, dwell_s: float) -> Any:
    from pentabot.sim.closed_loop import run_bench

    try:
        return run_bench(scenario, controller, seed=seed, switches=switches, dwell_s=dwell_s)
    except Exception as exc:  # one failing controller must not lose the whole report
        return exc


def _figures(res: Any) -> dict[str, float]:
    if isinstance(res, Exception):
        return {"error": float("nan")}
    return res.summary()


def _fmt(x: Any, spec: str = ".4f") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return format(x, spec)


def _table(rows: list[Row], dim: int, with_setting: bool = False) -> list[str]:
    head = (
        "| "
        + ("setting | " if with_setting else "")
        + "controller | "
        + " | ".join(f"rel. err {AXES[i]}" for i in range(dim))
    )
    head += " | speed mm/s | success | in 5% band | wall contacts |"
    sep = "|" + "---|" * (head.count("|") - 1)
    lines = [head, sep]
    for r in rows:
        f = r.figures
        cells = [r.setting] if with_setting else []
        cells.append(r.controller)
        if "error" in f:
            cells += ["failed"] + ["" for _ in range(dim + 3)]
        else:
            cells += [_fmt(f.get(f"rel_error_{AXES[i]}")) for i in range(dim)]
            cells += [
                _fmt(f.get("mean_speed_mm_s"), ".1f"),
                _fmt(f.get("success_rate"), ".2f"),
                _fmt(100 * f.get("time_in_band", float("nan")), ".1f") + "%",
                _fmt(f.get("contact_steps"), ".0f"),
            ]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


# ---------------------------------------------------------------- 1. controller comparison

def compare_controllers(
    scen_name: str, policies: list[Path], out: Path, seed: int, switches: int
) -> tuple[list[str], list[Row]]:
    """Section 1 for one scenario: the policy and both baselines on the same bench."""
    from pentabot.model.scenario import load_scenario

    scn = load_scenario(scen_name)
    dwell = 3.0
    ctls = _controllers(policies, scn)
    if scen_name == "transport":
        # The policy never saw the payload; give the baselines the same handicap (their nominal 2D model) beside
        # the versions that know it.
        ctls = [(lab + (" (knows the payload)" if not lab.startswith("policy") else ""), c) for lab, c in ctls]
        ctls += _controllers([], load_scenario("2d"), suffix=" (nominal 2D model)")
    rows: list[Row] = []
    figs: list[str] = []
    for label, ctl in ctls:
        res = _bench(scn, ctl, seed, switches, dwell)
        rows.append(Row(scen_name, label, "nominal", _figures(res)))
        if isinstance(res, Exception):
            rows[-1].controller += f" (error: {res})"
            continue
        fig = f"{scen_name}_{_tag(label)}.png"
        res.plot(out / fig)
        figs.append(f"![{scen_name} {label}]({fig})")
    what = {
        "2d": "2D multi-target",
        "transport": "2D transport, 1 g payload never seen in training",
        "3d": "3D multi-target",
    }[scen_name]
    mode = "continuous reference path (2 laps)" if scen_name == "transport" else f"{switches} switches x {dwell:g} s"
    lines = [
        f"### {what}",
        "",
        f"`pentabot bench control --scenario {scen_name} --controller <pid|model|policy.onnx> --seed {seed}"
        + (f" --switches {switches}`" if scen_name != "transport" else "`")
        + f"; {mode}.",
        "",
    ]
    lines += _table(rows, scn.dim) + [""] + figs[:2] + [""]
    return lines, rows


def findings(
    tables: dict[str, list[Row]],
    training: list[dict[str, Any]] | None = None,
    robust: dict[str, list[Row]] | None = None,
) -> list[str]:
    """Plain statements comparing the measured figures with the paper's claims."""
    out = ["## Findings against the paper", ""]
    two = tables.get("2d", [])
    pol = [r for r in two if r.controller.startswith("policy") and "error" not in r.figures]
    if pol:
        f = pol[0].figures
        ex, ey, sp = f["rel_error_x"], f["rel_error_y"], f["mean_speed_mm_s"]
        ok = ex <= PAPER_2D["rel_error"][0] and ey <= PAPER_2D["rel_error"][1]
        out.append(
            f"- 2D multi-target: the policy's relative mean error is {ex:.4f} (x) / {ey:.4f} (y) against the paper's "
            f"0.05 / 0.0608: {'meets' if ok else 'does not meet'} the paper's accuracy; mean speed {_fmt(sp, '.1f')} "
            f"mm/s against 62 mm/s ({'at or above' if math.isfinite(sp) and sp >= 62 else 'below'})."
        )
        best_base = min(
            (
                r
                for r in two
                if not r.controller.startswith("policy") and "error" not in r.figures and "error" not in r.controller
            ),
            key=lambda r: r.figures["rel_error_x"] + r.figures["rel_error_y"],
            default=None,
        )
        if best_base is not None:
            b = best_base.figures
            better = ex + ey < b["rel_error_x"] + b["rel_error_y"]
            out.append(
                f"- Policy vs classical control (2D): the best baseline ({best_base.controller}) has "
                f"{b['rel_error_x']:.4f} / {b['rel_error_y']:.4f}; the policy is {'more' if better else 'less'} "
                "accurate than it here, so the paper's claim that DRL beats classical control "
                f"{'holds' if better else 'does not hold'} on this simulated rig."
            )
    tr = [r for r in tables.get("transport", []) if r.controller.startswith("policy") and "error" not in r.figures]
    for r in tr:   # every policy: the main one and the ones beside it (an adaptive load gain or none)
        f = r.figures
        out.append(
            f"- Transport with the 1 g payload (never seen in training), {r.controller}: relative mean error "
            f"{f['rel_error_x']:.4f} / {f['rel_error_y']:.4f}, {100 * f['time_in_band']:.1f}% of the time inside the "
            f"5% band, {f['contact_steps']:.0f} steps with wall contact."
        )
    three = [r for r in tables.get("3d", []) if r.controller.startswith("policy") and "error" not in r.figures]
    if three:
        f = three[0].figures
        sp = f["mean_speed_mm_s"]
        out.append(
            f"- 3D multi-target: mean speed {_fmt(sp, '.1f')} mm/s against the paper's ~96 mm/s; relative error "
            + " / ".join(f"{f[f'rel_error_{a}']:.4f}" for a in AXES)
            + " (x/y/z): z is "
              f"{'noisier' if f['rel_error_z'] > max(f['rel_error_x'], f['rel_error_y']) else 'not noisier'} than x, y."
        )
        others = [r for r in tables.get("3d", []) if r.controller.startswith("policy") and "error" not in r.figures][1:]
        for r in others:
            g = r.figures
            out.append(
                f"- 3D, {r.controller}: relative error " + " / ".join(f"{g[f'rel_error_{a}']:.4f}" for a in AXES)
                + f", {_fmt(g['mean_speed_mm_s'], '.1f')} mm/s, success {_fmt(g['success_rate'], '.2f')}."
            )
    out += _training_findings(training or [])
    out += _robust_findings(robust or {})
    out.append("")
    return out


def _training_findings(records: list[dict[str, Any]]) -> list[str]:
    out: list[str] = []
    two = [r for r in records if r["scenario"] == "2d" and r["algo"] == "ppo"]
    for remap in (True, False):
        sel = [r for r in two if r["remap"] is remap and not r.get("randomized")]
        if sel:
            steps = ", ".join(
                f"seed {r['seed']}: "
                + (f"{r['paper_accuracy_steps'] / 1e6:.2f} M steps" if r["paper_accuracy_steps"] else "not reached")
                + f" (best mean rel. error {_fmt(r['best_mean_rel_error'])})"
                for r in sel
            )
            out.append(f"- 2D PPO, remapping {'on' if remap else 'off'}: the paper's accuracy was reached at {steps}.")
    if any(not r["remap"] for r in two):
        off_ok = all(r["paper_accuracy_steps"] for r in two if not r["remap"] and not r.get("randomized"))
        out.append(
            "- Remapping: the paper reports that training did not converge without it; "
            "here, training without remapping "
            + ("also converged" if off_ok else "did not converge in every run")
            + f" (compare the steps above; {len([r for r in two if not r['remap'] and not r.get('randomized')])} "
              "seed(s) without remapping: weak evidence)."
        )
    three: dict[str, dict[str, Any]] = {}
    for r in records:  # the longest run of each algorithm in 3D
        if r["scenario"] == "3d" and (
            r["algo"] not in three or (r["total_steps"] or 0) > (three[r["algo"]]["total_steps"] or 0)
        ):
            three[r["algo"]] = r

    def verdict(ppo_err: float, sac_err: float) -> str:
        if not (math.isfinite(ppo_err) and math.isfinite(sac_err)):
            return "cannot be judged from these runs."
        return "does not hold here." if ppo_err <= 1.5 * sac_err else "is consistent with these runs."

    if "ppo" in three and "sac" in three:
        ppo, sac = three["ppo"], three["sac"]

        def best_within(r: dict[str, Any], key: str, limit: float) -> float:
            xs, ys = np.asarray(r[key], float), np.asarray(r["curve_error"], float)
            sel = ys[xs <= limit * 1.01] if xs.size == ys.size else ys[:0]
            return float(sel.min()) if sel.size else float("nan")

        steps = min(ppo["total_steps"] or 0, sac["total_steps"] or 0)
        wall = min(max(ppo.get("curve_wall_s") or [0.0]), max(sac.get("curve_wall_s") or [0.0]))
        converged = math.isfinite(ppo["best_mean_rel_error"]) and ppo["best_mean_rel_error"] <= 0.05
        e_ppo, e_sac = best_within(ppo, "curve_steps", steps), best_within(sac, "curve_steps", steps)
        w_ppo, w_sac = best_within(ppo, "curve_wall_s", wall), best_within(sac, "curve_wall_s", wall)

        def ahead(a: float, b: float) -> str:
            if not (math.isfinite(a) and math.isfinite(b)):
                return "not comparable"
            return "PPO ahead" if a < b else "SAC ahead"

        out.append(
            f"- PPO vs SAC in 3D (seed {ppo['seed']} / {sac['seed']}): best mean relative error of the training "
            "evaluations within "
            f"{steps / 1e6:.2f} M env steps: PPO {_fmt(e_ppo)}, SAC {_fmt(e_sac)} ({ahead(e_ppo, e_sac)}); within "
            f"{wall / 60:.0f} min "
            f"of training on this machine: PPO {_fmt(w_ppo)}, SAC {_fmt(w_sac)} ({ahead(w_ppo, w_sac)}). Over its "
            f"whole run ({(ppo['total_steps'] or 0) / 1e6:.1f} M steps) PPO reached "
            f"{_fmt(ppo['best_mean_rel_error'])}: the paper's finding that PPO does not converge in 3D "
            + ("does not hold on this simulator." if converged else "is consistent with this run.")
        )
    return out


def _robust_findings(robust: dict[str, list[Row]]) -> list[str]:
    out: list[str] = []
    for scen, rows in robust.items():
        ctls = list(dict.fromkeys(r.controller for r in rows))
        for c in ctls:
            lost = [
                r.setting
                for r in rows
                if r.controller == c and "error" not in r.figures and r.figures.get("time_in_band", 0.0) < 0.5
            ]
            out.append(
                f"- Robustness {scen}, {c}: "
                + (
                    f"less than half the time in the 5% band under {', '.join(lost)}."
                    if lost
                    else "within the 5% band at least half the time under every setting."
                )
            )
    return out


# ---------------------------------------------------------------- 2. training comparisons

def _read_evals(run: Path) -> dict[str, np.ndarray]:
    p = run / "evals.csv"
    if not p.is_file():
        return {}
    with open(p, encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return {}
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0] if k}


def compare_runs(runs: list[Path], out: Path) -> tuple[list[str], list[dict[str, Any]]]:
    """Learning curves and a table of training runs (PPO vs SAC, remap on vs off, ...); also one record per run."""
    lines = ["## 2. Training comparisons (from run folders)", ""]
    records: list[dict[str, Any]] = []
    if not runs:
        return lines + [
            "No run folders were given (`--runs`): PPO vs SAC in 3D and remapping on vs off were not compared in this "
            "report.",
            "",
        ], records
    from pentabot.extras import pyplot

    plt = pyplot("the experiments report's figures")

    fig, axs = plt.subplots(1, 2, figsize=(11, 4))
    lines += [
        "| run | scenario | algo | remap | seed | env steps | wall time | env steps/s | best mean rel. err | paper 2D "
        "accuracy reached at |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for run in runs:
        meta_p = run / "meta.json"
        if not meta_p.is_file():
            raise UsageError(f"{run} is not a run folder (no meta.json)")
        meta = json.loads(meta_p.read_text())
        summary = json.loads((run / "summary.json").read_text()) if (run / "summary.json").is_file() else {}
        ev = _read_evals(run)
        remap = "on" if meta.get("remap", True) else "off"
        label = f"{run.name}: {meta['algo'].upper()}, remap {remap}, seed {meta.get('seed')}"
        best = float("nan")
        if ev:
            errs = np.mean([ev[k] for k in ev if k.startswith("rel_error_")], axis=0)
            best = float(np.min(errs))
            axs[0].plot(ev["step"], errs, label=label)
            axs[1].plot(ev["train_wall_s"] / 60.0, errs, label=label)
        reached = "n/a"
        reached_steps = None
        if meta["scenario"] == "2d":
            reached = "not reached"
            if ev and "rel_error_y" in ev:
                ok = np.flatnonzero(
                    (ev["rel_error_x"] <= PAPER_2D["rel_error"][0]) & (ev["rel_error_y"] <= PAPER_2D["rel_error"][1])
                )
                if ok.size:
                    reached_steps = float(ev["step"][ok[0]])
                    reached = f"{ev['step'][ok[0]] / 1e6:.2f} M steps, {ev['train_wall_s'][ok[0]] / 60:.1f} min"
        curve = (
            (ev["step"].tolist(), np.mean([ev[k] for k in ev if k.startswith("rel_error_")], axis=0).tolist())
            if ev
            else ([], [])
        )
        curve_wall = ev["train_wall_s"].tolist() if ev else []
        cfg_text = (run / "config.yaml").read_text() if (run / "config.yaml").is_file() else ""
        import yaml

        randomized = any(float(v) > 0 for v in ((yaml.safe_load(cfg_text) or {}).get("randomize") or {}).values())
        records.append(
            {
                "run": run.name,
                "randomized": randomized,
                "scenario": meta["scenario"],
                "algo": meta["algo"],
                "remap": bool(meta.get("remap", True)),
                "seed": meta.get("seed"),
                "total_steps": summary.get("total_steps") or (int(max(curve[0])) if curve[0] else None),
                "train_wall_s": summary.get("train_wall_s"),
                "best_mean_rel_error": best,
                "paper_accuracy_steps": reached_steps,
                "curve_steps": curve[0],
                "curve_error": curve[1],
                "curve_wall_s": curve_wall,
            }
        )
        lines.append(
            f"| {run.name} | {meta['scenario']} | {meta['algo']} | {'on' if meta.get('remap', True) else 'off'} | "
            f"{meta.get('seed')} | {summary.get('total_steps', 'n/a')} | "
            f"{_fmt(summary.get('train_wall_s', float('nan')) / 60, '.1f')} min | "
            f"{_fmt(summary.get('env_steps_per_s', float('nan')), ',.0f')} | {_fmt(best)} | "
            f"{reached} |"
        )
    for ax, xl in zip(axs, ("env steps", "training wall time (min)"), strict=True):
        ax.set_xlabel(xl)
        ax.set_ylabel("mean relative error (bench evaluation)")
        ax.set_yscale("log")
        ax.axhline(np.mean(PAPER_2D["rel_error"]), color="k", ls="--", lw=0.8, label="paper 2D (mean of x, y)")
        ax.grid(alpha=0.3)
    axs[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "learning_curves.png", dpi=110)
    plt.close(fig)
    lines += ["", "Wall times depend on the load: the machine (2 cores) was shared with other jobs while these ran, so "
              "compare runs by env steps; the curves are the periodic bench evaluations of training (8 targets).", "",
              "![learning curves](learning_curves.png)", ""]
    return lines, records


# ---------------------------------------------------------------- 3. robustness

def perturbations(scn: Any) -> list[tuple[str, dict[str, Any]]]:
    """(label, scenario overrides) of the robustness sweep; the first is nominal."""
    visc = scn.fluid.viscosity_pa_s
    return [
        ("nominal", {}),
        ("noise 0 mm", {"camera__noise_m": 0.0}),
        ("noise 0.5 mm", {"camera__noise_m": 5e-4}),
        ("noise 1 mm", {"camera__noise_m": 1e-3}),
        ("latency 0 frames", {"camera__latency_frames": 0}),
        ("latency 2 frames", {"camera__latency_frames": 2}),
        ("latency 3 frames", {"camera__latency_frames": 3}),
        ("coil R -20%", {"coil_r_ohm": scn.coil_r_ohm * 0.8}),
        ("coil R +20%", {"coil_r_ohm": scn.coil_r_ohm * 1.2}),
        ("coil L -20%", {"coil_l_h": scn.coil_l_h * 0.8}),
        ("coil L +20%", {"coil_l_h": scn.coil_l_h * 1.2}),
        ("k -20%", {"k": scn.k * 0.8}),
        ("k +20%", {"k": scn.k * 1.2}),
        ("viscosity x0.5", {"fluid__viscosity_pa_s": visc * 0.5}),
        ("viscosity x2", {"fluid__viscosity_pa_s": visc * 2.0}),
    ]


def robustness(
    scen_name: str,
    policies: list[Path],
    out: Path,
    seed: int,
    switches: int,
    baselines: tuple[str, ...] = ("pid", "model"),
) -> tuple[list[str], list[Row]]:
    from tqdm import tqdm

    from pentabot.model.scenario import load_scenario

    nominal = load_scenario(scen_name)
    ctls = _controllers(
        policies, nominal, baselines
    )  # built once, for the nominal rig: the plant changes, the controller does not
    rows: list[Row] = []
    points = perturbations(nominal)
    for label, over in tqdm(points, desc=f"robustness {scen_name}", leave=False):
        try:
            plant = nominal.with_overrides(**over) if over else nominal
        except Exception as exc:
            rows.append(Row(scen_name, "all", label, {"error": float("nan")}))
            rows[-1].controller = f"(setting refused: {exc})"
            continue
        for clabel, ctl in ctls:
            rows.append(Row(scen_name, clabel, label, _figures(_bench(plant, ctl, seed, switches, 3.0))))
    lines = [
        f"### Robustness, {scen_name} ({switches} switches, seed {seed}; the controllers keep their nominal model)",
        "",
    ]
    lines += _table(rows, nominal.dim, with_setting=True)
    # Figure: mean relative error per setting and controller.
    from pentabot.extras import pyplot

    plt = pyplot("the experiments report's figures")

    labels = [p[0] for p in points]
    fig, ax = plt.subplots(figsize=(11, 4))
    width = 0.8 / max(len(ctls), 1)
    for j, (clabel, _) in enumerate(ctls):
        vals = []
        for lab in labels:
            r = next((r for r in rows if r.setting == lab and r.controller == clabel), None)
            f = r.figures if r else {}
            e = [f.get(f"rel_error_{a}", float("nan")) for a in AXES[: nominal.dim]]
            vals.append(float(np.mean(e)) if "error" not in f else float("nan"))
        ax.bar(np.arange(len(labels)) + j * width, vals, width, label=clabel)
    ax.set_xticks(np.arange(len(labels)) + 0.4 - width / 2)
    ax.set_xticklabels(labels, rotation=45, ha="right", fontsize=8)
    ax.set_ylabel("mean relative error")
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(out / f"robustness_{scen_name}.png", dpi=110)
    plt.close(fig)
    return lines + ["", f"![robustness {scen_name}](robustness_{scen_name}.png)", ""], rows


# ---------------------------------------------------------------- all

SECTIONS = ("compare-2d", "compare-transport", "compare-3d", "training", "robustness-2d", "robustness-3d")


def run_experiments(
    policy_2d: str | Path | None,
    policy_3d: str | Path | None,
    runs: list[str | Path],
    out_dir: str | Path,
    seed: int = 0,
    switches: int = 20,
    robust_switches: int = 6,
    sections: tuple[str, ...] = SECTIONS,
    extra_2d: Sequence[str | Path] = (),
    extra_3d: Sequence[str | Path] = (),
) -> Path:
    """Run the chosen sections, keep each in out_dir/sections/, and (re)write out_dir/report.md from all sections there.

    Sections run separately can so be combined into one report (e.g. 2D first, 3D when its policy exists).
    """
    bad = [x for x in sections if x not in SECTIONS]
    if bad:
        raise UsageError(f"unknown section(s) {', '.join(bad)}; choose from {', '.join(SECTIONS)}")
    p2 = Path(policy_2d) if policy_2d else None
    p3 = Path(policy_3d) if policy_3d else None
    for p in (p2, p3):
        if p is not None and not p.is_file():
            raise UsageError(f"policy file not found: {p}")
    extras2, extras3 = [Path(e) for e in extra_2d], [Path(e) for e in extra_3d]
    for p in extras2 + extras3:
        if not p.is_file():
            raise UsageError(f"policy file not found: {p}")
    pol2 = ([p2] if p2 else []) + extras2
    pol3 = ([p3] if p3 else []) + extras3
    run_paths = [Path(r) for r in runs]
    for r in run_paths:
        if not (r / "meta.json").is_file():
            raise UsageError(f"{r} is not a run folder (no meta.json)")
    out = Path(out_dir)
    sec_dir = out / "sections"
    sec_dir.mkdir(parents=True, exist_ok=True)
    for name in sections:
        t0 = time.perf_counter()
        rows: list[Any] = []
        if name.startswith("compare-"):
            scen = name.split("-", 1)[1]
            lines, rows = compare_controllers(scen, pol3 if scen == "3d" else pol2, out, seed, switches)
        elif name == "training":
            lines, rows = compare_runs(run_paths, out)
        else:
            scen = name.split("-", 1)[1]
            lines, rows = robustness(scen, pol3 if scen == "3d" else pol2, out, seed, robust_switches)
        lines.append(
            f"_Section computed in {time.perf_counter() - t0:.0f} s on {time.strftime('%Y-%m-%d %H:%M')}; "
            f"policies: 2D {', '.join(f'`{_shown(p)}`' for p in pol2) or 'none'}, 3D "
            f"{', '.join(f'`{_shown(p)}`' for p in pol3) or 'none'}, seed {seed}._"
        )
        (sec_dir / f"{name}.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
        data = [r.__dict__ if isinstance(r, Row) else r for r in rows]
        (sec_dir / f"{name}.json").write_text(json.dumps(data, indent=1, default=float), encoding="utf-8")
    return assemble_report(out)


def _shown(path: Path) -> str:
    """A policy's path as a report shows it: relative to the working directory when inside it (a
    shipped policy found by name is absolute), so the report reads the same on every checkout."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def assemble_report(out: Path) -> Path:
    """report.md from the sections present in out/sections (in the fixed order), with findings first."""
    sec_dir = out / "sections"
    tables: dict[str, list[Row]] = {}
    training: list[dict[str, Any]] = []
    robust: dict[str, list[Row]] = {}
    for name in SECTIONS:
        j = sec_dir / f"{name}.json"
        if not j.is_file():
            continue
        data = json.loads(j.read_text())
        if name.startswith("compare-"):
            tables[name.split("-", 1)[1]] = [Row(**r) for r in data]
        elif name == "training":
            training = data
        else:
            robust[name.split("-", 1)[1]] = [Row(**r) for r in data]
    lines = [
        "# Maglev-Pentabot experiments report",
        "",
        f"Assembled {time.strftime('%Y-%m-%d %H:%M')} by `pentabot experiments`. All runs are in the simulator "
        "(point-dipole field, mineral oil, camera model with noise and one frame of latency); each table names the "
        "`pentabot bench control` command that reproduces a row.",
        "",
    ]
    lines += findings(tables, training, robust)
    heads = {"compare-2d": "## 1. Policies against the classical baselines", "training": "## 2. Training comparisons",
             "robustness-2d": "## 3. Robustness"}
    done_heads: set[str] = set()
    for name in SECTIONS:
        md = sec_dir / f"{name}.md"
        if not md.is_file():
            continue
        head = heads.get(name) or ("## 1. Policies against the classical baselines" if name.startswith("compare") else
                                   "## 3. Robustness" if name.startswith("robustness") else "")
        if head and head not in done_heads:
            lines += [head, ""]
            done_heads.add(head)
        text = md.read_text(encoding="utf-8")
        if text.startswith("## "):  # the section's own heading duplicates the group heading
            text = text.split("\n", 2)[2] if text.count("\n") >= 2 else ""
        lines += [text, ""]
    sweeps = sorted(sec_dir.glob("sweep-*.md"))  # written by `pentabot sweep --report`
    if sweeps:
        lines += ["## 4. Comparisons over seeds (`pentabot sweep`)", ""]
        lines += [md.read_text(encoding="utf-8") for md in sweeps]
    missing = [n for n in SECTIONS if not (sec_dir / f"{n}.md").is_file()]
    if missing:
        lines += ["## Not run", "", "Sections not in this report: " + ", ".join(missing) + ".", ""]
    report = out / "report.md"
    report.write_text("\n".join(lines), encoding="utf-8")
    return report
