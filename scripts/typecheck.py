"""Run pyright (configured in pyproject.toml) and hold its error count per file to a baseline.

    python scripts/typecheck.py [--pyright node_modules/.bin/pyright] [--update]

Fails when a file has more errors than scripts/pyright-baseline.json allows (a file missing
from it allows none) or when a project import does not resolve, printing the errors. When
files have fewer errors than allowed it says so: run with --update to lower the baseline
(it never raises a count; fix the new error instead).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BASELINE = ROOT / "scripts" / "pyright-baseline.json"


def run_pyright(pyright: str, python: str) -> list[dict]:
    """Pyright's error diagnostics for the project (paths relative to the repository root)."""
    proc = subprocess.run([pyright, "--outputjson", "--pythonpath", python], cwd=ROOT, capture_output=True, text=True)
    try:
        report = json.loads(proc.stdout)
    except json.JSONDecodeError:
        sys.exit(f"typecheck: pyright gave no report (exit {proc.returncode}): {proc.stderr.strip()[-500:]}")
    errors = [d for d in report["generalDiagnostics"] if d["severity"] == "error"]
    for d in errors:
        d["file"] = str(Path(d["file"]).resolve().relative_to(ROOT))
    return errors


def describe(d: dict) -> str:
    line = d["range"]["start"]["line"] + 1
    first = d["message"].splitlines()[0]
    return f"{d['file']}:{line}: {first} ({d.get('rule', 'error')})"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pyright", default=str(ROOT / "node_modules" / ".bin" / "pyright"))
    ap.add_argument("--python", default=sys.executable, help="the interpreter whose packages resolve imports")
    ap.add_argument("--update", action="store_true", help="lower the baseline to the counts of this run")
    args = ap.parse_args()
    if not Path(args.pyright).exists():
        sys.exit(f"typecheck: {args.pyright} not found: run `npm ci` (package.json) first")
    errors = run_pyright(args.pyright, args.python)
    counts = Counter(d["file"] for d in errors)
    allowed: dict[str, int] = json.loads(BASELINE.read_text()) if BASELINE.is_file() else {}
    unresolved = [d for d in errors if d.get("rule") == "reportMissingImports"]
    if args.update:
        start = allowed if BASELINE.is_file() else dict(counts)  # the first baseline is this run's counts
        lowered = {f: min(n, counts.get(f, 0)) for f, n in start.items() if counts.get(f, 0)}
        allowed = lowered
        BASELINE.write_text(json.dumps(dict(sorted(lowered.items())), indent=1) + "\n")
        print(f"typecheck: baseline now {sum(lowered.values())} errors in {len(lowered)} files")
    worse = sorted(f for f, n in counts.items() if n > allowed.get(f, 0))
    better = sorted(f for f, n in allowed.items() if counts.get(f, 0) < n)
    for d in unresolved:
        print(describe(d))
    for f in worse:
        print(f"{f}: {counts[f]} errors, the baseline allows {allowed.get(f, 0)}:")
        for d in errors:
            if d["file"] == f:
                print("  " + describe(d))
    total, base = sum(counts.values()), sum(allowed.values())
    print(f"typecheck: {total} pyright errors (baseline {base}), {len(unresolved)} unresolved imports")
    if better and not args.update:
        print(f"typecheck: {len(better)} file(s) now below the baseline: run `make typecheck-baseline` to lower it")
    return 1 if (worse or unresolved) else 0


if __name__ == "__main__":
    sys.exit(main())
