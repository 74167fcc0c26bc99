"""The model card's training table: what a run stopped before its summary still says about itself."""

from __future__ import annotations

import json

from pentabot.policies import find_shipped
from pentabot.training.model_card import card_text
from pentabot.training.run_archive import open_source


def test_a_run_stopped_before_its_summary_reports_its_latest_state(tmp_path):
    run, _ = open_source("pentabot3d_crossq", tmp_path / "unpacked")
    onnx = find_shipped("pentabot3d_crossq")
    assert onnx is not None
    (run.path / "summary.json").unlink(missing_ok=True)  # as a run killed before it wrote one
    (run.path / "latest").mkdir()
    (run.path / "latest" / "state.json").write_text(json.dumps({"num_timesteps": 90_000, "train_wall_s": 1200.0}))
    text = card_text(run.path, onnx, benches=[])
    assert "# pentabot3d_crossq.onnx: CrossQ policy for scenario `3d`" in text
    assert "| algorithm | CrossQ (sb3-contrib) |" in text
    assert "| env steps trained | 90000 |" in text
    assert "| wall time | 1200 s (20.0 min) |" in text and "| training speed | 75 env steps/s" in text


def test_a_best_model_that_is_the_weight_average_says_so(tmp_path):
    import yaml

    run, _ = open_source("pentabot3d_crossq", tmp_path / "unpacked")
    onnx = find_shipped("pentabot3d_crossq")
    assert onnx is not None
    best = run.path / "best" / "best.json"
    saved = json.loads(best.read_text())
    best.write_text(json.dumps({**saved, "weights": "actor"}))
    assert "weight average" not in card_text(run.path, onnx, benches=[])
    best.write_text(json.dumps({**saved, "weights": "average"}))
    cfg = yaml.safe_load(run.config_path.read_text())
    run.config_path.write_text(yaml.safe_dump({**cfg, "policy_average_steps": 20000}))
    assert "the actor's weight average over the last 20,000 env steps" in card_text(run.path, onnx, benches=[])
