"""One training run's folder: what made it (config, command, revision, versions) and what it made (models, logs).

Layout of runs/<scenario>-<algo>-<name>/:
  meta.json        run format, package and observation-layout versions, git revision, scenario, algo, seed
  config.yaml      the resolved hyperparameters the run used
  command.txt      every command line that started or resumed the run, one per line
  tb/              TensorBoard logs
  checkpoints/     periodic model snapshots, one folder step_<N>/ each (model.zip, vecnormalize.pkl if used)
  latest/          the newest state to resume from (model.zip, vecnormalize.pkl, replay_buffer.pkl, state.json)
  best/            the model with the best bench score so far (model.zip, vecnormalize.pkl, best.json)
  final/           the model at the end of training
  evals.csv        every periodic bench evaluation
  progress.csv     training speed (env steps/s) over time
  summary.json     total steps, wall time, env steps/s, best score, time to the paper's 2D accuracy
  code.diff        the uncommitted changes of the checkout the run started from (only if it had any)
"""

from __future__ import annotations

import json
import platform
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pentabot.errors import UsageError

# Bump when the folder layout or meta.json keys change in a way older code cannot read.
RUN_FORMAT = 1
MODEL_KINDS = ("best", "final", "latest")


def git_revision(cwd: Path | None = None) -> str:
    """The repository's HEAD commit, or "unknown" outside a git checkout (or before the first commit)."""
    root = cwd or Path(__file__).resolve().parent
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    rev = out.stdout.strip()
    return rev if out.returncode == 0 and rev else "unknown"


def uncommitted_code(cwd: Path | None = None) -> str | None:
    """`git diff HEAD` of the package and the training files (the code a run trains with beyond its commit):
    "" for a clean tree, None outside a git checkout."""
    root = cwd or Path(__file__).resolve().parent
    try:
        top = subprocess.run(["git", "rev-parse", "--show-toplevel"], cwd=root, capture_output=True, text=True,
                             timeout=10)
        if top.returncode != 0:
            return None
        out = subprocess.run(
            ["git", "diff", "HEAD", "--", "pentabot", "training"], cwd=top.stdout.strip(), capture_output=True,
            text=True, timeout=30,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout if out.returncode == 0 else None


def machine_description() -> str:
    """A one-line description of this machine for model cards (CPU model, cores, OS)."""
    import os

    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu or platform.machine()}, {os.cpu_count()} logical cores, {platform.system()} {platform.release()}"


def current_versions() -> dict[str, Any]:
    """Versions a run folder is tied to: run format, package version, observation layout."""
    from pentabot import __version__
    from pentabot.model.observation import OBS_LAYOUT_VERSION

    return {"run_format": RUN_FORMAT, "pentabot_version": __version__, "obs_layout_version": int(OBS_LAYOUT_VERSION)}


@dataclass
class RunFolder:
    """A run folder on disk; `meta` is the parsed meta.json."""

    path: Path
    meta: dict[str, Any]

    # ---- paths -------------------------------------------------------------------------
    @property
    def tb_dir(self) -> Path:
        return self.path / "tb"

    @property
    def checkpoints_dir(self) -> Path:
        return self.path / "checkpoints"

    def model_dir(self, kind: str) -> Path:
        """Folder of the best / final / latest model."""
        if kind not in MODEL_KINDS:
            raise UsageError(f"unknown model kind {kind!r}; choose one of {', '.join(MODEL_KINDS)}")
        return self.path / kind

    @property
    def config_path(self) -> Path:
        return self.path / "config.yaml"

    # ---- content -----------------------------------------------------------------------
    def latest_state(self) -> dict[str, Any]:
        """latest/state.json (env steps, wall and CPU time of training so far), {} where latest/ has none."""
        path = self.path / "latest" / "state.json"
        return json.loads(path.read_text(encoding="utf-8")) if path.is_file() else {}

    def config(self) -> dict[str, Any]:
        """The resolved hyperparameters saved with the run."""
        import yaml

        if not self.config_path.is_file():
            raise UsageError(f"{self.path}: no config.yaml; this is not a complete run folder")
        return yaml.safe_load(self.config_path.read_text(encoding="utf-8"))

    def write_config(self, config: dict[str, Any]) -> None:
        import yaml

        self.config_path.write_text(yaml.safe_dump(config, sort_keys=False), encoding="utf-8")

    def write_meta(self) -> None:
        (self.path / "meta.json").write_text(json.dumps(self.meta, indent=2) + "\n", encoding="utf-8")

    def append_command(self, argv: list[str] | None = None) -> None:
        """Record the command line that started or resumed this run."""
        argv = sys.argv if argv is None else argv
        line = " ".join(shlex.quote(a) for a in argv)
        stamp = time.strftime("%Y-%m-%dT%H:%M:%S")
        with open(self.path / "command.txt", "a", encoding="utf-8") as f:
            f.write(f"{stamp}  {line}\n")

    def append_csv(self, name: str, row: dict[str, Any]) -> None:
        """Append one row to a CSV file of the run (header written on first use). A file begun by an older
        version keeps its columns: the row is written in the header's order, a column the row lacks empty
        and a key the header lacks left out, so a resumed run's file stays one table."""
        p = self.path / name
        new = not p.exists()
        header = list(row)
        if not new:
            with open(p, encoding="utf-8") as f:
                first = f.readline().rstrip("\n")
            if first:
                header = first.split(",")
        with open(p, "a", encoding="utf-8") as f:
            if new:
                f.write(",".join(header) + "\n")
            f.write(",".join(_fmt(row[k]) if k in row else "" for k in header) + "\n")

    def find_model(self, kind: str) -> Path:
        """Path of model.zip of the best / final / latest model; clear error if it is missing."""
        p = self.model_dir(kind) / "model.zip"
        if not p.is_file():
            have = [k for k in MODEL_KINDS if (self.path / k / "model.zip").is_file()]
            hint = f"available: {', '.join(have)}" if have else "the run has saved no model yet"
            raise UsageError(f"{self.path}: no {kind} model ({p} missing); {hint}")
        return p


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def create_run(
    runs_dir: Path, scenario_name: str, algo: str, name: str | None, meta_extra: dict[str, Any]
) -> RunFolder:
    """Make a new run folder runs_dir/<scenario>-<algo>-<name or timestamp>; refuse to reuse one."""
    label = name or time.strftime("%Y%m%d-%H%M%S")
    path = Path(runs_dir) / f"{scenario_name}-{algo}-{label}"
    if path.exists():
        raise UsageError(f"run folder {path} already exists; choose another --name or continue it with --resume {path}")
    path.mkdir(parents=True)
    for sub in ("tb", "checkpoints"):
        (path / sub).mkdir()
    diff = uncommitted_code()
    meta = {
        **current_versions(),
        "git_rev": git_revision(),
        # whether the checkout had uncommitted changes; they are kept in code.diff beside meta.json
        "git_dirty": None if diff is None else bool(diff),
        "scenario": scenario_name,
        "algo": algo,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "machine": machine_description(),
        "python": platform.python_version(),
        **meta_extra,
    }
    run = RunFolder(path, meta)
    run.write_meta()
    if diff:
        (path / "code.diff").write_text(diff, encoding="utf-8")
    return run


def open_run(path: str | Path, check_versions: bool = True) -> RunFolder:
    """Open an existing run folder; refuse, naming both versions, one made by another version."""
    p = Path(path)
    meta_path = p / "meta.json"
    if not p.is_dir():
        raise UsageError(f"run folder not found: {p}")
    if not meta_path.is_file():
        raise UsageError(f"{p} is not a run folder (no meta.json); give a folder made by `pentabot train`")
    try:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise UsageError(f"{meta_path}: cannot read: {exc}") from None
    if not isinstance(meta, dict):
        raise UsageError(f"{meta_path}: not a JSON object")
    if check_versions:
        now = current_versions()
        labels = {
            "run_format": "run folder format",
            "obs_layout_version": "observation layout version",
            "pentabot_version": "pentabot version",
        }
        from pentabot.model.observation import SUPPORTED_VERSIONS

        for key, label in labels.items():
            if key == "obs_layout_version" and meta.get(key) in SUPPORTED_VERSIONS:
                continue  # every supported layout still builds (the run's config names it)
            if meta.get(key) != now[key]:
                raise UsageError(
                    f"{p} was made with {label} {meta.get(key)!r} but this is {label} {now[key]!r}; "
                    "retrain with this version (or use the version that made it)"
                )
    for key in ("scenario", "algo"):
        if key not in meta:
            raise UsageError(f"{meta_path}: missing key {key!r}; the run folder is incomplete")
    return RunFolder(p, meta)
