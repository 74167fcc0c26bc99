"""`pentabot plot LOG`: trajectory and error figures (like the paper's Fig. 8) from a run log (CSV or MCAP)."""

from __future__ import annotations

import argparse

from pentabot import cli_args as ca


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", type=ca.input_file("run log"),
                   help="run log written by `pentabot run`, `demo` or the daemon: its .csv or its .mcap")
    p.add_argument("--out", default=None, type=ca.output_file("--out", (".png", ".pdf", ".svg")),
                   help="figure path (default: next to the log, .png)")
    p.add_argument("--truth", action="store_true",
                   help="score the simulator's true position (software loop) instead of the camera estimate")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    import numpy as np

    from pentabot.errors import UsageError
    from pentabot.host.session import score_trace
    from pentabot.host.telemetry_log import read_log
    from pentabot.model.results import report

    meta, rows = read_log(args.log)
    if rows and any(c not in rows[0] for c in ("cycle", "t_s")):
        raise UsageError(f"{args.log}: not a telemetry log of `pentabot run` or `pentabot demo` (no cycle and t_s "
                         "columns)")
    cycles = [r for r in rows if not r.get("event")]
    if not cycles:
        raise UsageError(f"{args.log}: no control cycles in the log (did the run stop before its first cycle?)")
    try:
        dim = int(meta.get("dim", 3 if "pos_z_m" in cycles[0] else 2))
        n_coils = int(meta.get("n_coils", sum(1 for k in cycles[0] if k.startswith("action_"))))
    except (TypeError, ValueError):
        raise UsageError(f"{args.log}: corrupt log header (dim / n_coils are not numbers)") from None
    if dim not in (2, 3) or not 1 <= n_coils <= 5:
        raise UsageError(f"{args.log}: corrupt log header (dim {dim}, n_coils {n_coils})")
    axes = "xyz"[:dim] if dim == 3 else "xy"
    which = "true_pos" if args.truth else "pos"

    def col(name: str) -> np.ndarray:
        try:
            return np.array([float(r[name]) if r.get(name, "") != "" else np.nan for r in cycles])
        except KeyError:
            raise UsageError(f"{args.log}: not a telemetry log of this scenario (no column {name!r})") from None
        except ValueError as exc:
            raise UsageError(f"{args.log}: column {name!r} has a value that is not a number ({exc})") from None

    t = col("t_s")
    pos = np.column_stack([col(f"{which}_{a}_m") for a in axes])
    meas = np.column_stack([col(f"pos_{a}_m") for a in axes])
    target = np.column_stack([col(f"target_{a}_m") for a in axes])
    duty = np.column_stack([col(f"duty_{i}") for i in range(n_coils)])
    extent = np.asarray(meta.get("workspace_size_m") or np.ptp(target, axis=0) + 1e-3, float)
    res = score_trace(str(meta.get("scenario", "?")), extent, t, pos, meas, target, duty,
                      str(meta.get("controller", "?")))
    stops = [r for r in rows if r.get("event") == "stop"]
    print(
        f"{args.log}: {len(cycles)} cycles, {t[-1] - t[0]:.2f} s; stop: "
        f"{stops[-1]['detail'] if stops else 'none logged (crashed?)'}"
    )
    print(report(res))
    out = Path(args.out) if args.out else Path(args.log).with_suffix(".png")
    res.plot(out)
    print(f"wrote {out}")
    return 0
