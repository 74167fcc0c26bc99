"""`pentabot bench policy` times each policy file's run and act, one row per file (figures, not thresholds)."""

from __future__ import annotations

import json
from pathlib import Path

import pentabot
from pentabot.cli import main

POLICIES = Path(pentabot.__file__).parent / "policies"


def test_bench_policy_prints_a_row_per_policy(capsys):
    files = [str(POLICIES / "pentabot2d_ppo.onnx"), str(POLICIES / "pentabot3d_robust.onnx")]
    assert main(["bench", "policy", "--controller", *files, "--calls", "20", "--repeats", "2", "--json", "-"]) == 0
    doc = json.loads(capsys.readouterr().out)
    rows = {r["policy"]: r for r in doc["tables"][0]["rows"]}
    assert set(rows) == {"pentabot2d_ppo.onnx", "pentabot3d_robust.onnx"}
    for r in rows.values():
        assert r["nodes"] == 8   # the shipped graphs carry no no-op nodes
        assert r["bound_run_us"] > 0 and r["plain_run_us"] > 0 and r["act_us"] > 0
        assert abs(r["act_over_plain"] - r["act_us"] / r["plain_run_us"]) < 1e-3 * r["act_over_plain"]


def test_bench_policy_refuses_a_policy_for_another_rig(capsys):
    assert main(["bench", "policy", "--controller", str(POLICIES / "pentabot3d_ppo.onnx"), "--scenario", "2d",
                 "--calls", "10", "--repeats", "1"]) == 2
    assert "another rig" in capsys.readouterr().err
