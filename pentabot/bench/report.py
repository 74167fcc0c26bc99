"""One way for the benches to time and report: median of timed repeats, a printed table, and
the same figures as JSON with `--json PATH` (`-` for stdout, which then holds only the JSON)."""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


def median_per_call_s(fn: Callable[[], object], calls: int, repeats: int) -> float:
    """Median over `repeats` timed runs of `calls` calls of `fn`, in seconds per call."""
    if calls < 1 or repeats < 1:
        raise ValueError("calls and repeats must be >= 1")
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        times.append((time.perf_counter() - t0) / calls)
    return statistics.median(times)


@dataclass
class Column:
    """One table column: its key in the row dicts, header and format spec (e.g. '.2f')."""

    key: str
    header: str
    fmt: str = ""


@dataclass
class Table:
    """A bench's figures: rows of named values, printed aligned or written as JSON."""

    title: str
    columns: Sequence[Column]
    rows: list[dict[str, Any]] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def add(self, **values: Any) -> None:
        self.rows.append(values)

    def render(self) -> str:
        def cell(col: Column, row: dict[str, Any]) -> str:
            v = row.get(col.key)
            if v is None:
                return "-"
            return format(v, col.fmt) if col.fmt and not isinstance(v, str) else str(v)

        cells = [[cell(c, r) for c in self.columns] for r in self.rows]
        widths = [max([len(c.header)] + [len(row[i]) for row in cells]) for i, c in enumerate(self.columns)]
        head = "  ".join(c.header.rjust(w) if i else c.header.ljust(w)
                         for i, (c, w) in enumerate(zip(self.columns, widths, strict=True)))
        body = ["  ".join(v.rjust(w) if i else v.ljust(w) for i, (v, w) in enumerate(zip(row, widths, strict=True)))
                for row in cells]
        return "\n".join([self.title, head, *body, *self.notes])

    def as_json(self) -> dict[str, Any]:
        return {"title": self.title, "columns": [c.key for c in self.columns], "rows": self.rows, "notes": self.notes}


def add_json_option(parser: argparse.ArgumentParser) -> None:
    """The bench's `--json PATH` option."""
    from pentabot import cli_args as ca

    parser.add_argument("--json", metavar="PATH", default=None, type=ca.output_file("--json", stdout=True),
                        help="also write the figures as JSON to PATH ('-': to stdout instead of the table)")


def emit(args: argparse.Namespace, *tables: Table, meta: dict[str, Any] | None = None) -> None:
    """Print the tables, and write them as JSON where `--json` asks for it."""
    target = getattr(args, "json", None)
    if target != "-":
        print("\n\n".join(t.render() for t in tables))
    if target is None:
        return
    doc = json.dumps({**(meta or {}), "tables": [t.as_json() for t in tables]}, indent=1, default=float)
    if target == "-":
        sys.stdout.write(doc + "\n")
    else:
        Path(target).write_text(doc + "\n")
        print(f"wrote {target}")
