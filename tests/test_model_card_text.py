"""The model card's training table: what a run stopped before its summary still says about itself."""

from __future__ import annotations

import json

from pentabot.policies import find_shipped
from pentabot.training.model_card import card_text
from pentabot.training.run_archive import open_source


def test_a_run_stopped_before_its_summary_reports_its_latest_state(tmp_path):
    run, _ = open_source("pentabot3d_crossq", tmp_path / "unpacked")
    onnx = find_shipped("pentabot3d_crossq")
    assert onnx is not None and not (run.path / "summary.json").exists()
    (run.path / "latest").mkdir()
    (run.path / "latest" / "state.json").write_text(json.dumps({"num_timesteps": 90_000, "train_wall_s": 1200.0}))
    text = card_text(run.path, onnx, benches=[])
    assert "# pentabot3d_crossq.onnx: CrossQ policy for scenario `3d`" in text
    assert "| algorithm | CrossQ (sb3-contrib) |" in text
    assert "| env steps trained | 90000 |" in text
    assert "| wall time | 1200 s (20.0 min) |" in text and "| training speed | 75 env steps/s" in text
