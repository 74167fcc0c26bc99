"""`pentabot bench field`'s one-ball figures: the field evaluation a controller does once per period
and the Jacobians from it, each timed, printed per scenario."""

from __future__ import annotations

import re

from pentabot.bench.field import one_ball_times_us
from pentabot.cli import main
from pentabot.model.scenario import load_scenario


def test_one_ball_times_are_three_positive_figures():
    t_at, t_jac, t_fresh = one_ball_times_us(load_scenario("2d"), repeats=1)
    assert t_at > 0 and t_jac > 0 and t_fresh > 0


def test_bench_field_prints_the_one_ball_table(capsys):
    assert main(["bench", "field", "--scenario", "2d", "--points", "2", "--n", "16", "--repeats", "1"]) == 0
    text = capsys.readouterr().out
    assert "one ball, as a controller's allocation calls it" in text
    assert re.search(r"^2d\s+\d+\s+\d+\s+\d+$", text, re.M), text
