"""Smoke run of the libFuzzer harness on the C++ frame decoder + core dispatch (ASan/UBSan).

A longer run: `make -C firmware fuzz FUZZ_SECONDS=600`.
"""

from __future__ import annotations

import subprocess


def test_libfuzzer_smoke_run_finds_nothing(build_target, tmp_path):
    fuzzer = build_target("native") / "native" / "fuzz-core"
    proc = subprocess.run(
        [str(fuzzer), "-runs=30000", "-seed=1", "-max_len=256", f"-artifact_prefix={tmp_path}/"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert "Done 30000 runs" in proc.stderr
    assert not list(tmp_path.glob("crash-*"))
