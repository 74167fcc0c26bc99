"""`pentabot bench control` and run_bench: seeded and repeatable, writes its CSV and figure,
prints the paper's figures beside its own, and reports bad options as errors."""

from __future__ import annotations

import csv
import re

import numpy as np
import pytest

from pentabot.cli import main
from pentabot.sim.closed_loop import reference, run_bench
from pentabot.model.scenario import load_scenario


def test_same_seed_same_trajectory_other_seed_other_targets():
    a = run_bench("2d", "pid", seed=3, switches=2, dwell_s=0.5)
    b = run_bench("2d", "pid", seed=3, switches=2, dwell_s=0.5)
    np.testing.assert_array_equal(a.pos_m, b.pos_m)
    np.testing.assert_array_equal(a.duty, b.duty)
    c = run_bench("2d", "pid", seed=4, switches=2, dwell_s=0.5)
    assert not np.array_equal(a.target_m, c.target_m)


def test_reference_has_the_requested_switches_inside_the_inner_80_percent():
    s = load_scenario("3d")
    mode, ref, starts, start = reference(s, seed=0, switches=20, dwell_s=3.0, path_laps=1)
    assert mode == "switch" and len(starts) == 20 and len(ref) == 20 * 300
    assert np.all(np.abs(ref - s.workspace_center_m) <= 0.4 * s.workspace_size_m + 1e-12)
    np.testing.assert_array_equal(start, s.workspace_center_m)
    mode, ref, starts, _ = reference(load_scenario("transport"), 0, 20, 3.0, path_laps=1)
    assert mode == "path" and len(starts) == 0 and np.ptp(ref[:, 1]) > 0.01  # lower -> upper -> back


def test_noise_override_changes_what_the_controller_sees():
    quiet = run_bench("2d", "model", seed=0, switches=1, dwell_s=0.5, noise_m=0.0)
    assert quiet.noise_m == 0.0
    np.testing.assert_allclose(quiet.meas_m[1:], quiet.pos_m[:-1], atol=1e-12)  # 1 frame late, no noise
    loud = run_bench("2d", "model", seed=0, switches=1, dwell_s=0.5, noise_m=1e-3)
    assert np.std(loud.meas_m[1:] - loud.pos_m[:-1]) > 5e-4


def test_cli_prints_the_table_and_writes_csv_and_figure(tmp_path, capsys):
    out = tmp_path / "bench"
    rc = main(["bench", "control", "--scenario", "2d", "--controller", "model", "--switches", "2", "--dwell-s", "1",
               "--out", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "relative mean error x" in text and "0.05" in text and "0.0608" in text and "62" in text
    # the controller's own compute, one act per control period (200 of them), CPU and wall
    assert re.search(r"controller compute per period \(model, 200 periods\): CPU p50 \d+ / p99 \d+ / max \d+ us, "
                     r"wall p50 \d+", text), text
    with open(out / "run.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 200 and {"t_s", "pos_x_m", "target_y_m", "duty_1", "current_0_a"} <= set(rows[0])
    assert (out / "trajectory.png").stat().st_size > 10_000


def test_cli_sweep_prints_one_row_per_setting(capsys):
    rc = main(["bench", "control", "--scenario", "2d", "--controller", "pid", "--switches", "1", "--dwell-s", "0.3",
               "--sweep", "latency"])
    assert rc == 0
    text = capsys.readouterr().out
    for frames in (0, 1, 2, 3):
        assert f"{frames} frame(s)" in text


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--controller", "lqr"], "unknown controller 'lqr'"),
        (["--controller", "missing.onnx"], "policy file not found"),
        (["--scenario", "4d"], "unknown scenario '4d'"),
        (["--switches", "0"], "argument --switches: must be a whole number in [1, "),
        (["--noise-mm", "-1"], "argument --noise-mm: must be in [0, 100] mm"),
    ],
)
def test_cli_bad_options_are_errors_not_tracebacks(argv, message, capsys):
    rc = main(["bench", "control", *argv, "--no-figure", "--out", "/nonexistent/never"])
    assert rc == 2
    assert message in capsys.readouterr().err
