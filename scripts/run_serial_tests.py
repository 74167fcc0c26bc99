"""Run the wall-clock (`serial`) tests of tests/conftest.py, one pytest process per file.

`make test` calls this before the parallel pass. One process per file: run together in one process
on this project's 2-core VM, the HIL runs lost the ball and the dashboard's e-stop took 1.5-1.9 s,
while each file alone passes (the cause, something one test leaves behind in the process, is not
found yet). Extra arguments go to every pytest call; the exit code is the first failure's.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from conftest import SERIAL_FILES, SERIAL_TESTS  # noqa: E402  (tests/ is not a package)


def main(argv: list[str]) -> int:
    files = sorted(SERIAL_FILES)
    # files that hold single serial tests besides the all-serial ones
    others = sorted({p.name for p in (ROOT / "tests").glob("test_*.py")
                     if p.name not in SERIAL_FILES and any(t in p.read_text() for t in SERIAL_TESTS)})
    code = 0
    for name in files + others:
        rc = subprocess.call([sys.executable, "-m", "pytest", "-m", "serial", str(ROOT / "tests" / name), *argv])
        if rc not in (0, 5) and code == 0:  # 5: no test selected (a file whose serial tests are all skipped)
            code = rc
    return code


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
