"""`pentabot bench robust`: one controller on a matrix of plants and sensors it was not built
for, each on several seeded target sequences, scored with the paper's metrics.

The controller keeps only what it was given: its nominal scenario, or the scenario passed as
--model-scenario (an identified rig); the plant of each condition is the nominal scenario
changed as the conditions file says (pentabot/bench/robust_conditions.toml, or --conditions
FILE). Each condition runs the closed loop (pentabot.sim.closed_loop.run_bench) per seed.
Whether a condition is physically feasible (every target of its sequences can be held on
that plant within the current limit, field not near-null, ball clear of the coils:
pentabot.sim.area.feasible_points) is printed beside it. Output: a table, a heat-map figure
(success, relative error, time in band), a CSV and one summary line naming the worst cell.
A cell is --seeds x --switches targets (default 4 x 5 = 20, the issue's 18/20 bar); --jobs N
runs conditions in N processes (a run's time is the controller's: the model-based one's
Gauss-Newton allocation is ~60 % of it, the physics ~25 %).
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pentabot import cli_args as ca

DEFAULT_CONDITIONS = Path(__file__).resolve().parent / "robust_conditions.toml"
KEYS = {
    "name": str,
    "k_scale": float,
    "k_scatter": float,
    "coil_r_scale": float,
    "coil_l_scale": float,
    "mass_scale": float,
    "drag_scale": float,
    "tilt_deg": float,
    "shift_mm": float,
    "noise_mm": float,
    "latency_frames": int,
    "drop_prob": float,
    "outlier_prob": float,
    "start": str,
    "field": str,
    "scenario": str,
    "dims": list,
}


@dataclass
class Condition:
    """One row of the matrix: a change to the plant or the sensor (see the conditions file)."""

    name: str
    settings: dict[str, Any] = field(default_factory=dict)

    def applies_to(self, dim: int) -> bool:
        return dim in self.settings.get("dims", [2, 3])


@dataclass
class Cell:
    """The results of one condition over the seeds."""

    condition: str
    reached: int
    switches: int
    rel_error: float  # mean over axes and seeds
    time_in_band: float
    contacts: int
    feasible_fraction: float  # of the targets (and the start) the plant can hold
    wall_s: float
    hold_need: float = float("nan")  # largest hold current over the targets / the current limit (margin left)

    @property
    def success(self) -> float:
        return self.reached / self.switches if self.switches else float("nan")

    @property
    def feasible(self) -> bool:
        return self.feasible_fraction >= 1.0


def load_conditions(path: str | Path) -> list[Condition]:
    """The conditions of a TOML file, validated (one clear line naming a bad key)."""
    from pentabot.config import load_file
    from pentabot.errors import ConfigError

    data = load_file(path)
    rows = data.get("condition")
    if set(data) - {"condition"} or not isinstance(rows, list) or not rows:
        raise ConfigError(f"{path}: needs one or more [[condition]] tables and nothing else")
    out = []
    for i, row in enumerate(rows):
        where = f"{path}: condition[{i}]"
        if not isinstance(row, dict) or "name" not in row:
            raise ConfigError(f"{where} needs a 'name'")
        for key, value in row.items():
            want = KEYS.get(key)
            if want is None:
                raise ConfigError(f"{where}: unknown key '{key}' (known: {', '.join(sorted(KEYS))})")
            ok = isinstance(value, want) or (want is float and isinstance(value, int) and not isinstance(value, bool))
            if not ok or (want is float and not math.isfinite(float(value))):
                raise ConfigError(f"{where}: '{key}' must be {want.__name__}, got {value!r}")
        if row.get("start", "hold") not in ("hold", "floor"):
            raise ConfigError(f"{where}: 'start' must be 'hold' or 'floor', got {row['start']!r}")
        if row.get("field", "dipole") not in ("dipole", "finite"):
            raise ConfigError(f"{where}: 'field' must be 'dipole' or 'finite', got {row['field']!r}")
        for key in ("k_scale", "coil_r_scale", "coil_l_scale", "mass_scale", "drag_scale"):
            if key in row and not 0.05 <= row[key] <= 20:
                raise ConfigError(f"{where}: '{key}' = {row[key]} must be within [0.05, 20]")
        settings = {k: v for k, v in row.items() if k != "name"}
        out.append(Condition(str(row["name"]), settings))
    return out


def _rotate(axis, angle_rad: float, rng):
    """`axis` (D,) tilted by `angle_rad` about a random direction perpendicular to it."""
    import numpy as np

    a = np.asarray(axis, float)
    if a.size == 2:
        c, s = math.cos(angle_rad), math.sin(angle_rad) * rng.choice([-1.0, 1.0])
        return np.array([c * a[0] - s * a[1], s * a[0] + c * a[1]])
    perp = np.cross(a, rng.standard_normal(3))
    perp /= np.linalg.norm(perp)
    return math.cos(angle_rad) * a + math.sin(angle_rad) * perp


def plant_for(condition: Condition, nominal, seed: int = 0):
    """The plant scenario of a condition: the nominal one (or the condition's own scenario) changed."""
    import numpy as np

    from pentabot.model.scenario import load_scenario

    s = condition.settings
    base = nominal
    if "scenario" in s:
        # another rig's plant (the transport payload) run at the nominal's timing: a 1 ms controller
        # on the 10 ms transport file ran at 10 ms, with a 100 fps camera its tracker did not expect
        cam = nominal.camera
        base = load_scenario(s["scenario"]).with_overrides(
            check=False, control_period_s=nominal.control_period_s, substep_s=nominal.substep_s,
            camera__fps=cam.fps, camera__latency_frames=cam.latency_frames)
    rng = np.random.default_rng([seed, sum(map(ord, condition.name))])
    c = base.n_coils
    over: dict[str, Any] = {}
    gain = base.coil_k_scale * s.get("k_scale", 1.0)
    if "k_scatter" in s:
        gain = gain * (1.0 + s["k_scatter"] * rng.choice([-1.0, 1.0], c) * rng.uniform(0.5, 1.0, c))
    if not np.allclose(gain, base.coil_k_scale):
        over["coil_k_scale"] = gain
    if "coil_r_scale" in s:
        over["coil_r_ohm_by_coil"] = base.coil_r_each_ohm * s["coil_r_scale"]
    if "coil_l_scale" in s:
        over["coil_l_h_by_coil"] = base.coil_l_each_h * s["coil_l_scale"]
    if "mass_scale" in s:
        over["ball_mass_kg"] = base.ball_mass_kg * s["mass_scale"]
    if "drag_scale" in s:
        over["fluid__drag_scale"] = base.fluid.drag_scale * s["drag_scale"]
    if "tilt_deg" in s:
        over["coil_axes"] = np.array([_rotate(a, math.radians(s["tilt_deg"]), rng) for a in base.coil_axes])
    if "shift_mm" in s:
        d = rng.standard_normal((c, base.dim))
        shift = d / np.linalg.norm(d, axis=1, keepdims=True) * s["shift_mm"] * 1e-3
        over["coil_centers_m"] = base.coil_centers_m + shift
    if "noise_mm" in s:
        over["camera__noise_m"] = s["noise_mm"] * 1e-3
    for key in ("latency_frames", "drop_prob", "outlier_prob"):
        if key in s:
            over[f"camera__{key}"] = s[key]
    if "field" in s:
        over["field_model__model"] = s["field"]
    # unchecked: a plant no current can hold is a result (flagged infeasible), not an error
    return base.with_overrides(check=False, **over) if over else base


def run_condition(
    condition: Condition,
    nominal,
    model,
    controller_spec: str,
    seeds: list[int],
    switches: int,
    dwell_s: float,
    laps: float,
    gains_path: str | None,
    handover: bool = True,
) -> Cell:
    """All seeds of one condition; the controller is rebuilt on its model for each run."""
    import numpy as np

    from pentabot.model.controllers.factory import make_controller
    from pentabot.model.targets import target_sequence
    from pentabot.sim.area import feasible_points
    from pentabot.sim.closed_loop import run_bench

    t0 = time.perf_counter()
    plant = plant_for(condition, nominal)
    start = condition.settings.get("start", "hold")
    reached = total = contacts = 0
    errs, bands, pts = [], [], []
    for seed in seeds:
        ctl = make_controller(controller_spec, model, gains_path)  # on its model, not the plant
        res = run_bench(plant, ctl, seed=seed, switches=switches, dwell_s=dwell_s, path_laps=laps, start=start,
                        handover=handover)
        m = res.metrics
        reached += sum(s.reached for s in m.switches)
        total += len(m.switches)
        contacts += int(np.count_nonzero(res.contact))
        errs.append(float(np.mean(m.rel_error)))
        bands.append(float(m.time_in_band))
        if plant.episode.target_mode == "path":
            pts.append(np.asarray(plant.episode.path_waypoints_m))
        else:
            pts.append(target_sequence(plant, switches, seed=seed, margin=0.8))
    targets = np.unique(np.concatenate(pts), axis=0)
    feasible = feasible_points(targets, plant)
    need = hold_need(targets, plant)
    return Cell(
        condition.name,
        reached,
        total,
        float(np.mean(errs)),
        float(np.mean(bands)),
        contacts,
        float(np.mean(feasible)),
        time.perf_counter() - t0,
        need,
    )


def _run_job(job: tuple) -> Cell:
    """run_condition on one argument tuple (what a worker process gets)."""
    cond, nominal, model, spec, seeds, switches, dwell_s, laps, gains, handover = job
    return run_condition(cond, nominal, model, spec, seeds, switches, dwell_s, laps, gains, handover=handover)


def hold_need(targets_m, plant) -> float:
    """The largest current any target needs to be held on `plant`, over the current limit: near 1 the
    hold leaves no current to accelerate with (feasible, but marginal); above 1 it is infeasible."""
    import numpy as np

    from pentabot.model.field import hold_currents

    cur, resid = hold_currents(np.atleast_2d(targets_m), plant, limit_a=1e3)
    need = np.where(resid < 1e-4, np.abs(cur).max(axis=1), np.inf)
    return float(need.max() / plant.current_limit_a)


def worst(cells: list[Cell]) -> Cell:
    """The worst feasible cell: lowest success (time in band for a path), then largest error."""
    pool = [c for c in cells if c.feasible] or cells
    return min(pool, key=lambda c: (c.success if c.switches else c.time_in_band, c.time_in_band, -c.rel_error))


# The robust-policy goal per cell: a target switch cell passes at >= 90 % of its targets reached
# (18/20) and >= 85 % of the time in the 5 % band; a path cell (the 1 g transport) at >= 90 % in band.
GOAL_SUCCESS = 0.9
GOAL_IN_BAND = 0.85
GOAL_PATH_IN_BAND = 0.9


def meets_goal(cell: Cell) -> bool:
    """Whether `cell` meets the goal above."""
    if not cell.switches:
        return cell.time_in_band >= GOAL_PATH_IN_BAND
    return cell.success >= GOAL_SUCCESS - 1e-12 and cell.time_in_band >= GOAL_IN_BAND


def goal_summary(cells: list[Cell]) -> str:
    """One line: how many feasible cells meet the goal, and how the others miss it."""
    feasible = [c for c in cells if c.feasible]
    missed = [c for c in feasible if not meets_goal(c)]

    def how(c: Cell) -> str:
        reached = f"{c.reached}/{c.switches}, " if c.switches else "path, "
        return f"{c.condition} ({reached}{c.time_in_band * 100:.1f} %)"

    line = (f"goal (>= {GOAL_SUCCESS:.0%} of targets reached and >= {GOAL_IN_BAND:.0%} in band; a path >= "
            f"{GOAL_PATH_IN_BAND:.0%} in band) met in {len(feasible) - len(missed)} of {len(feasible)} feasible cells")
    if len(feasible) < len(cells):
        line += f" ({len(cells) - len(feasible)} infeasible not counted)"
    return line + (": missed " + ", ".join(how(c) for c in missed) if missed else "")


def table(cells: list[Cell]) -> str:
    """The printed matrix, one row per condition."""
    lines = [
        f"{'condition':<24} {'success':>9} {'rel err %':>9} {'in band %':>9} {'contacts':>8} "
        f"{'feasible':>9} {'hold %':>7} {'wall s':>7}"
    ]
    for c in cells:
        succ = f"{c.reached}/{c.switches}" if c.switches else "path"
        feas = "yes" if c.feasible else f"NO {c.feasible_fraction * 100:.0f}%"
        lines.append(
            f"{c.condition:<24} {succ:>9} {c.rel_error * 100:>9.2f} {c.time_in_band * 100:>9.1f} "
            f"{c.contacts:>8d} {feas:>9} {c.hold_need * 100:>7.0f} {c.wall_s:>7.1f}"
        )
    return "\n".join(lines)


def write_csv(path: Path, cells: list[Cell], scenario: str, controller: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            [
                "scenario",
                "controller",
                "condition",
                "reached",
                "switches",
                "success",
                "rel_error",
                "time_in_band",
                "contacts",
                "feasible_fraction",
                "hold_need",
                "wall_s",
            ]
        )
        for c in cells:
            w.writerow(
                [
                    scenario,
                    controller,
                    c.condition,
                    c.reached,
                    c.switches,
                    f"{c.success:.4f}",
                    f"{c.rel_error:.5f}",
                    f"{c.time_in_band:.4f}",
                    c.contacts,
                    f"{c.feasible_fraction:.3f}",
                    f"{c.hold_need:.3f}",
                    f"{c.wall_s:.2f}",
                ]
            )


def read_csv(path: Path, scenario: str, controller: str) -> list[Cell]:
    """The cells of a robust.csv that write_csv wrote for `scenario` and `controller` (UsageError
    for a file that is not one, or is another rig's or controller's)."""
    from pentabot.errors import UsageError

    try:
        with path.open(newline="") as f:
            reader = csv.DictReader(f)
            rows = list(reader)
        needed = {"scenario", "controller", "condition", "reached", "switches", "time_in_band"}
        if not rows or not needed <= set(reader.fieldnames or ()):
            raise ValueError(f"no rows with the columns {sorted(needed)}")
        cells = [
            Cell(r["condition"], int(r["reached"]), int(r["switches"]), float(r["rel_error"]),
                 float(r["time_in_band"]), int(r["contacts"]), float(r["feasible_fraction"]), float(r["wall_s"]),
                 float(r.get("hold_need") or "nan"))  # files from before the column: unknown
            for r in rows
        ]
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise UsageError(f"--update: {path} is not a robust.csv of `pentabot bench robust` ({exc}); "
                         "run the whole matrix into --out first") from None
    other = {(r["scenario"], r["controller"]) for r in rows} - {(scenario, controller)}
    if other:
        raise UsageError(f"--update: {path} holds {sorted(other)}, not scenario {scenario!r}, controller "
                         f"{controller!r}; pick that controller's --out")
    return cells


def merge_cells(old: list[Cell], new: list[Cell], order: list[str]) -> list[Cell]:
    """`old` with the conditions of `new` replaced (or added), in the conditions file's `order`
    (conditions it no longer names last)."""
    by_name = {c.condition: c for c in old} | {c.condition: c for c in new}
    rank = {name: i for i, name in enumerate(order)}
    return sorted(by_name.values(), key=lambda c: rank.get(c.condition, len(rank)))


def plot(path: Path, cells: list[Cell], title: str) -> None:
    """Heat map: one row per condition; columns success, relative error, time in band."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    cols = [
        ("success", [c.success for c in cells], "RdYlGn", 0.0, 1.0),
        ("rel. error %", [c.rel_error * 100 for c in cells], "RdYlGn_r", 0.0, 10.0),
        ("time in band %", [c.time_in_band * 100 for c in cells], "RdYlGn", 0.0, 100.0),
    ]
    fig, axes = plt.subplots(1, 3, figsize=(9, 0.32 * len(cells) + 1.4), sharey=True)
    for ax, (label, vals, cmap, lo, hi) in zip(axes, cols, strict=True):
        v = np.array(vals, float)[:, None]
        ax.imshow(np.where(np.isfinite(v), v, np.nan), cmap=cmap, vmin=lo, vmax=hi, aspect="auto")
        for i, x in enumerate(v[:, 0]):
            text = "-" if not np.isfinite(x) else (f"{x:.2f}" if label == "success" else f"{x:.1f}")
            ax.text(0, i, text + ("" if cells[i].feasible else " (inf.)"), ha="center", va="center", fontsize=7)
        ax.set_xticks([0])
        ax.set_xticklabels([label])
        ax.xaxis.tick_top()
    axes[0].set_yticks(range(len(cells)))
    axes[0].set_yticklabels([c.condition for c in cells], fontsize=7)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """Options of `pentabot bench robust`."""
    p.add_argument(
        "--scenario", default="2d", type=ca.SCENARIO, help="nominal rig: 2d, 3d or a scenario .toml (default 2d)"
    )
    p.add_argument(
        "--controller",
        default="model",
        type=ca.CONTROLLER,
        help="pid, model, a shipped policy (e.g. pentabot2d_ppo) or POLICY.onnx (default model)",
    )
    p.add_argument(
        "--model-scenario",
        default=None,
        type=ca.SCENARIO,
        help="the scenario the controller is built on, e.g. an identified rig.toml (default --scenario)",
    )
    p.add_argument(
        "--conditions",
        default=str(DEFAULT_CONDITIONS),
        type=ca.input_file("conditions file", text=True),
        help="conditions file (default pentabot/bench/robust_conditions.toml); copy it to add your own",
    )
    p.add_argument(
        "--only",
        default=None,
        type=ca.text("condition names", max_len=2000),
        help="comma-separated condition names to run (default all)",
    )
    p.add_argument("--seeds", type=ca.integer(1, 1000), default=4, help="target sequences per condition (default 4)")
    p.add_argument(
        "--switches", type=ca.integer(1, 1000), default=5, help="target switches per sequence (default 5: 20 per cell)"
    )
    p.add_argument(
        "--dwell-s",
        type=ca.number(0.0, 600.0, lo_open=True),
        default=2.0,
        help="time each target is held, s (default 2)",
    )
    p.add_argument(
        "--laps", type=ca.number(0.0, 100.0, lo_open=True), default=1.0, help="laps of the transport path (default 1)"
    )
    p.add_argument(
        "--gains", default=None, type=ca.input_file("gains file", text=True), help="gains file for pid/model"
    )
    p.add_argument(
        "--out",
        default=None,
        type=ca.output_dir("output folder"),
        help="output folder (default out/bench/robust_SCENARIO_CONTROLLER)",
    )
    p.add_argument(
        "--update",
        action="store_true",
        help="with --only: replace those rows of the robust.csv already in --out (a whole matrix of this "
        "controller, run before), keep the others, and redraw the figure and the worst cell from all of them",
    )
    p.add_argument(
        "--cold-start",
        action="store_true",
        help="do not tell the controller the duties holding the ball at the start (default: bumpless handover)",
    )
    p.add_argument(
        "--jobs", type=ca.integer(1, 64), default=1,
        help="conditions run in parallel processes (default 1; each process takes one core)",
    )
    p.add_argument("--no-figure", action="store_true", help="skip the heat map")


def run(args: argparse.Namespace) -> int:
    """Run the matrix, print the table and the summary line, write CSV and figure."""
    from tqdm import tqdm

    from pentabot.errors import UsageError
    from pentabot.model.controllers.factory import make_controller
    from pentabot.model.scenario import load_scenario

    if args.seeds < 1 or args.switches < 1 or not args.dwell_s > 0:
        raise UsageError("--seeds and --switches must be >= 1 and --dwell-s > 0")
    nominal = load_scenario(args.scenario)
    model = load_scenario(args.model_scenario) if args.model_scenario else nominal
    make_controller(args.controller, model, args.gains)  # refuse a bad controller before the long run
    conds = [c for c in load_conditions(args.conditions) if c.applies_to(nominal.dim)]
    order = [c.name for c in conds]  # the matrix's row order, for --update's merge
    if args.only:
        want = {x.strip() for x in args.only.split(",") if x.strip()}
        unknown = want - {c.name for c in conds}
        if unknown:
            raise UsageError(f"--only: unknown condition(s) {sorted(unknown)}; known: {[c.name for c in conds]}")
        conds = [c for c in conds if c.name in want]
    label = Path(args.controller).stem
    out = Path(args.out) if args.out else Path("out") / "bench" / f"robust_{nominal.name}_{label}"
    if args.update and not args.only:
        raise UsageError("--update replaces the rows --only names; without --only run the whole matrix instead")
    previous = read_csv(out / "robust.csv", nominal.name, label) if args.update else []
    t0 = time.perf_counter()
    jobs = [(cond, nominal, model, args.controller, list(range(args.seeds)), args.switches, args.dwell_s, args.laps,
             args.gains, not args.cold_start) for cond in conds]
    desc = f"robust {nominal.name} {label}"
    if args.jobs > 1 and len(jobs) > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(min(args.jobs, len(jobs))) as pool:
            cells = list(tqdm(pool.map(_run_job, jobs), total=len(jobs), desc=desc, leave=False))
    else:
        cells = [_run_job(job) for job in tqdm(jobs, desc=desc, leave=False)]
    wall = time.perf_counter() - t0
    print(
        f"bench robust: scenario {nominal.name}, controller {label} "
        f"(model: {model.name}, {model.source or 'built-in'}), "
        f"{args.seeds} seeds x {args.switches} switches x {args.dwell_s:g} s per condition, "
        + ("cold start (the controller is not told the holding duties)" if args.cold_start
           else "bumpless start (the controller is told the duties holding the ball)")
    )
    print(table(cells))
    if args.update:
        cells = merge_cells(previous, cells, order)
        print(f"--update: these {len(jobs)} rows replace theirs in {out / 'robust.csv'} ({len(cells)} rows)")
    infeasible = [c.condition for c in cells if not c.feasible]
    if infeasible:
        print(
            "physically infeasible (some target cannot be held on that plant within the current limit, "
            "area.feasible_points): " + ", ".join(infeasible)
        )
    write_csv(out / "robust.csv", cells, nominal.name, label)
    if not args.no_figure:
        plot(out / "robust.png", cells, f"bench robust: {nominal.name}, {label}")
    w = worst(cells)
    score = f"{w.reached}/{w.switches} reached" if w.switches else "path"
    print(
        f"worst cell: {nominal.name} {label}: '{w.condition}' {score}, {w.time_in_band * 100:.1f} % in band, "
        f"rel error {w.rel_error * 100:.2f} %; wall time {wall:.0f} s ({len(jobs)} conditions run)"
    )
    print(goal_summary(cells))
    print(f"wrote {out / 'robust.csv'}" + ("" if args.no_figure else f", {out / 'robust.png'}"))
    return 0
