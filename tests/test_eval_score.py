"""The training-time evaluation's score (what best/ keeps) and the run's CSV files it is logged to."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from pentabot.model.scenario import load_scenario
from pentabot.training.evaluate import bench_score, evaluate_on_bench
from pentabot.training.run_folder import create_run


def test_score_is_error_minus_success_plus_contact_cost():
    rel = np.array([0.02, 0.04])
    assert bench_score(rel, 1.0, 0.05) == pytest.approx(0.03 - 0.05)
    assert bench_score(rel, 0.5, 0.05, contact_steps=10, contact_step_cost=0.002) == pytest.approx(0.03 - 0.025 + 0.02)
    assert bench_score(np.array([np.nan, 0.0]), 1.0, 0.05) == float("inf")


class _Drop:
    """Coils off: the ball falls to the floor and stays in contact."""

    name = "off"

    def reset(self) -> None:
        pass

    def act(self, inp):
        return np.zeros(2)


def test_evaluation_counts_wall_contacts_and_charges_them():
    scn = load_scenario("2d")
    cfg = {"seed": 1, "n_targets": 1, "dwell_s": 0.5, "success_weight": 0.05}
    free = evaluate_on_bench(_Drop(), scn, cfg)
    assert free.contact_steps > 10  # on the floor from its fall on
    charged = evaluate_on_bench(_Drop(), scn, {**cfg, "contact_step_cost": 0.01})
    assert charged.contact_steps == free.contact_steps
    assert charged.score == pytest.approx(free.score + 0.01 * free.contact_steps)
    assert free.as_row()["contact_steps"] == free.contact_steps


def test_a_csv_begun_with_fewer_columns_stays_one_table(tmp_path):
    run = create_run(tmp_path, "2d", "ppo", "csv", {})
    run.append_csv("evals.csv", {"step": 1, "score": 0.5})
    run.append_csv("evals.csv", {"step": 2, "score": 0.25, "contact_steps": 3})
    run.append_csv("evals.csv", {"step": 3})
    with open(run.path / "evals.csv", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    assert rows == [["step", "score"], ["1", "0.5"], ["2", "0.25"], ["3", ""]]
