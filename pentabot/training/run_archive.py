"""Run checkpoints that ship (pentabot/policies/runs/<policy>.zip): the model a shipped policy was
exported from, with its run's meta.json, config.yaml and summary, so `pentabot train --from` can
continue it on a clean checkout.

An archive holds meta.json, config.yaml, summary.json (if any) and <kind>/model.zip (+
vecnormalize.pkl) for the one model kind it was packed from, plus archive.json naming that kind.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

from pentabot.errors import UsageError
from pentabot.policies import POLICY_DIR
from pentabot.training.run_folder import MODEL_KINDS, RunFolder, open_run

SHIPPED_RUNS_DIR = POLICY_DIR / "runs"


def pack_run(run_path: str | Path, out_zip: str | Path, kind: str = "best") -> Path:
    """Write the archive of a run's `kind` model (best, final or latest) to `out_zip`."""
    run = open_run(run_path, check_versions=False)
    model = run.find_model(kind)
    out = Path(out_zip)
    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name in ("meta.json", "config.yaml", "summary.json", "command.txt", "code.diff"):
            if (run.path / name).is_file():
                z.write(run.path / name, name)
        for f in sorted(model.parent.iterdir()):
            if f.is_file() and f.name != "replay_buffer.pkl":
                z.write(f, f"{kind}/{f.name}")
        z.writestr("archive.json", json.dumps({"run": run.path.name, "kind": kind}, indent=2) + "\n")
    return out


def resolve_source(source: str | Path) -> Path:
    """A run folder (or RUN/best|final|latest), an archive file, or a shipped archive's name (pentabot2d_robust)."""
    p = Path(source)
    if p.exists():
        return p
    shipped = SHIPPED_RUNS_DIR / f"{p.stem}.zip"
    if shipped.is_file():
        return shipped
    have = ", ".join(sorted(f.stem for f in SHIPPED_RUNS_DIR.glob("*.zip"))) or "none"
    raise UsageError(f"--from {source}: no such run folder or archive (shipped run checkpoints: {have})")


def open_source(source: str | Path, unpack_dir: Path) -> tuple[RunFolder, str]:
    """(the run folder, the model kind to continue) of a run folder or archive (unpacked into `unpack_dir`)."""
    p = resolve_source(source)
    if p.is_dir() and p.name in MODEL_KINDS and (p.parent / "meta.json").is_file():
        run = open_run(p.parent)  # RUN/final, RUN/latest, RUN/best: that model of the run
        run.find_model(p.name)
        return run, p.name
    if p.is_dir():
        run = open_run(p)
        kind = "best" if (run.path / "best" / "model.zip").is_file() else "latest"
        return run, kind
    if not zipfile.is_zipfile(p):
        raise UsageError(f"--from {p}: neither a run folder nor a run archive (.zip)")
    with zipfile.ZipFile(p) as z:
        names = set(z.namelist())
        if "archive.json" not in names or "meta.json" not in names:
            raise UsageError(f"--from {p}: not a run archive (no archive.json / meta.json); make one with pack_run")
        kind = json.loads(z.read("archive.json"))["kind"]
        dest = unpack_dir / p.stem
        z.extractall(dest)
    return open_run(dest), kind
