"""The portable firmware core's native C++ unit tests (firmware/tests/unit/test_core/), run under ASan/UBSan.

They include the golden frames of protocol/golden.json (converted at build time), so the
C++ codec is checked against the same bytes as the Python codec.
"""

from __future__ import annotations

import subprocess

import pytest


@pytest.fixture(scope="module")
def native(build_target):
    return build_target("native") / "native"


def test_native_unit_tests_pass(native):
    proc = subprocess.run([str(native / "test-core")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
    assert "FAIL" not in proc.stdout
    assert "golden_frames_encode_and_decode_byte_for_byte" in proc.stdout


def test_platformio_runner_reads_every_test_of_the_real_output(native):
    """The custom runner of `pio test -e native` (PlatformIO is not installed here: its parser alone)."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "firmware" / "tests" / "unit" / "test_custom_runner.py"
    spec = importlib.util.spec_from_file_location("pio_test_runner", path)
    assert spec is not None and spec.loader is not None
    runner = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(runner)
    out = subprocess.run([str(native / "test-core")], capture_output=True, text=True, timeout=120).stdout
    parsed = [p for p in map(runner.parse_line, out.splitlines()) if p is not None]
    results, end = parsed[:-1], parsed[-1]
    n_tests = int(end[1].split()[0])
    assert end[0] == "END" and len(results) == n_tests > 10
    assert all(kind == "PASS" for kind, _ in results)
    assert runner.parse_line("FAIL frame_roundtrip") == ("FAIL", "frame_roundtrip")
    assert runner.parse_line("  test_core.cpp:12: CHECK failed: x == 1") is None  # a detail line


def test_native_golden_include_comes_from_golden_json(native):
    import json

    from pentabot.protocol import golden

    inc = (native / "golden_frames.inc").read_text()
    frames = json.loads(golden.GOLDEN_PATH.read_text())["frames"]
    assert inc.count("GOLDEN(") == len(frames)
    for entry in frames:
        first = ", ".join(f"0x{b:02X}" for b in bytes.fromhex(entry["hex"]))
        assert first in inc


def test_native_codec_bench_reports_both_messages(native):
    import json

    proc = subprocess.run(
        [str(native / "bench-codec"), "2000", "3"], capture_output=True, text=True, timeout=60, check=True
    )
    data = json.loads(proc.stdout)
    assert data["set_duties"]["frame_bytes"] == 16 and data["telemetry"]["frame_bytes"] == 59
    assert data["duties_ack"]["frame_bytes"] == 18
    assert all(v["encode_ns"] > 0 and v["decode_ns"] > 0 for v in data.values())
