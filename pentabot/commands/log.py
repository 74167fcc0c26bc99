"""`pentabot log`: run logs between formats. `pentabot log convert IN OUT` turns a CSV
telemetry log into its MCAP twin (Foxglove, PlotJuggler) or back; the format is the suffix."""

from __future__ import annotations

import argparse

from pentabot import cli_args as ca

DESCRIPTION = """\
Every run (`pentabot run`, `pentabot demo`, the daemon) writes both formats: the crash-safe
CSV (one row per control cycle, readable after kill -9) and an MCAP file beside it with
typed channels (/pentabot/state, /target, /action, /duties, /firmware, /timing, /events and
the camera as foxglove.CompressedImage). `convert` makes one from the other, e.g. to
rebuild the MCAP of a run that was killed, or to read an MCAP in a spreadsheet.

examples:
  pentabot log convert out/demo/telemetry.csv          # -> out/demo/telemetry.mcap
  pentabot log convert run.mcap --out /tmp/run.csv
  pentabot log info out/demo/telemetry.mcap
"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.description = DESCRIPTION
    sub = p.add_subparsers(dest="log_command", metavar="ACTION")
    c = sub.add_parser("convert", help="CSV -> MCAP or MCAP -> CSV (by the suffix)")
    c.add_argument("src", type=ca.input_file("run log"), help="a run log: .csv (with its .meta.json) or .mcap")
    c.add_argument("--out", default=None, type=ca.output_file("--out", (".csv", ".mcap")),
                   help="the log to write, .mcap or .csv (default: next to SRC with the other suffix)")
    c.add_argument("--force", action="store_true", help="overwrite dst if it exists")
    i = sub.add_parser("info", help="what a run log holds: rows, cycles, events, channels")
    i.add_argument("src", type=ca.input_file("run log"), help="a run log: .csv or .mcap")


def read_run_log(src: str) -> tuple[dict, list[dict[str, str]]]:
    """A run log's (meta, rows), or a UsageError when SRC is no run log (suffix, columns)."""
    from pathlib import Path

    from pentabot.errors import UsageError
    from pentabot.host.telemetry_log import read_log

    p = Path(src)
    if p.suffix not in (".csv", ".mcap"):
        raise UsageError(f"{p}: a run log is a .csv or a .mcap file, not {p.suffix or 'a file without suffix'}")
    meta, rows = read_log(p)
    if any(c not in meta.get("columns", []) for c in ("cycle", "t_s")):
        raise UsageError(f"{p}: not a run log of `pentabot run`, `demo` or the daemon (no cycle and t_s columns)")
    return meta, rows


def convert(src: str, dst: str | None = None, force: bool = False) -> tuple[int, str]:
    """Convert a run log; (rows written, the destination path)."""
    from pathlib import Path

    from pentabot.errors import UsageError
    from pentabot.host.mcap_log import McapLog
    from pentabot.host.telemetry_log import TelemetryLog

    s = Path(src)
    d = Path(dst) if dst else s.with_suffix(".mcap" if s.suffix == ".csv" else ".csv")
    kinds = {".csv", ".mcap"}
    if s.suffix not in kinds:
        raise UsageError(f"{s}: a run log is a .csv or a .mcap file, not {s.suffix or 'a file without suffix'}")
    if d.suffix not in kinds:
        raise UsageError(f"--out {d}: write a .csv or a .mcap file")
    if s.suffix == d.suffix:
        raise UsageError(f"{s.name} and {d.name} are both {s.suffix}: nothing to convert")
    if d.exists() and not force:
        raise UsageError(f"{d} exists: pass --force to overwrite it")
    meta, rows = read_run_log(src)
    columns = [c for c in meta.pop("columns") if c != "event"]
    meta.pop("truncated", None)
    writer = McapLog(d, ["event", *columns], meta) if d.suffix == ".mcap" else TelemetryLog(d, columns, meta)
    with writer:
        for row in rows:
            writer.row({k: v for k, v in row.items() if v != ""})
    return len(rows), str(writer.path)


def run(args: argparse.Namespace) -> int:
    from pentabot.errors import UsageError

    if args.log_command == "convert":
        n, path = convert(args.src, args.out, args.force)
        print(f"wrote {path}: {n} rows")
        return 0
    if args.log_command == "info":
        meta, rows = read_run_log(args.src)
        cycles = [r for r in rows if not r.get("event")]
        events = [f"{r['event']}@{r.get('t_s', '')}" for r in rows if r.get("event")]
        span = f"{float(cycles[-1]['t_s']) - float(cycles[0]['t_s']):.2f} s" if cycles else "-"
        print(f"{args.src}: {len(cycles)} cycles over {span}, scenario {meta.get('scenario', '?')}, "
              f"controller {meta.get('controller', '?')}")
        print(f"  events: {', '.join(events) or 'none'}")
        if meta.get("truncated"):
            print(f"  cut short (writer killed?): read up to the last complete chunk ({meta['truncated']})")
        return 0
    raise UsageError("choose an action: pentabot log convert SRC DST, or pentabot log info SRC")
