"""A sweep's table and figure as a section of the experiments report (docs/experiments/report.md).

`pentabot sweep CONFIG --report DIR` writes DIR/sections/sweep-<name>.md (the table, the
differences with their intervals, the figure) and DIR/sweep-<name>.png, then reassembles
DIR/report.md from all its sections (pentabot.training.experiments.assemble_report).
"""

from __future__ import annotations

import re
import shutil
import time
from pathlib import Path

from pentabot.sweep.config import Sweep


def write_report_section(sweep: Sweep, out: Path, report_dir: Path, command: str) -> Path:
    """Put the sweep in `out` into the report in `report_dir`; returns the report."""
    from pentabot.training.experiments import assemble_report

    slug = re.sub(r"[^A-Za-z0-9._-]+", "-", sweep.name)
    sections = report_dir / "sections"
    sections.mkdir(parents=True, exist_ok=True)
    figure = report_dir / f"sweep-{slug}.png"
    if (out / "figure.png").is_file():
        shutil.copyfile(out / "figure.png", figure)
    table = (out / "table.md").read_text(encoding="utf-8")
    lines = [
        f"### Sweep `{sweep.name}`",
        "",
        f"`{command}`; each trial's run folder is in `{out}/runs/` and its `pentabot train` line in its "
        "command.txt.",
        "",
        table.rstrip(),
        "",
        f"![sweep {sweep.name}]({figure.name})",
        "",
        f"_Section written {time.strftime('%Y-%m-%d %H:%M')} from `{out}`._",
        "",
    ]
    (sections / f"sweep-{slug}.md").write_text("\n".join(lines), encoding="utf-8")
    return assemble_report(report_dir)
