"""`pentabot bench robust`: conditions file validation, the plants it builds, the feasibility
flag, and one tiny matrix through the CLI (1 seed, 1 switch, short dwell)."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from pentabot.bench import robust
from pentabot.cli import main
from pentabot.errors import ConfigError
from pentabot.model.scenario import load_scenario
from pentabot.sim.closed_loop import run_bench


def test_shipped_conditions_load_and_bad_keys_are_named(tmp_path):
    names = [c.name for c in robust.load_conditions(robust.DEFAULT_CONDITIONS)]
    assert "nominal" in names and "1 g payload transport" in names and len(names) >= 20
    bad = tmp_path / "c.toml"
    bad.write_text('[[condition]]\nname = "x"\nk_scael = 0.8\n')
    with pytest.raises(ConfigError, match="k_scael"):
        robust.load_conditions(bad)
    bad.write_text('[[condition]]\nname = "x"\nstart = "air"\n')
    with pytest.raises(ConfigError, match="start"):
        robust.load_conditions(bad)


def test_plants_change_what_the_condition_says():
    s = load_scenario("3d")
    plant = robust.plant_for(robust.Condition("t", {"tilt_deg": 3.0, "shift_mm": 2.0, "k_scatter": 0.1}), s)
    angles = np.degrees(np.arccos(np.clip(np.sum(plant.coil_axes * s.coil_axes, axis=1), -1, 1)))
    np.testing.assert_allclose(angles, 3.0, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(plant.coil_centers_m - s.coil_centers_m, axis=1), 0.002, atol=1e-9)
    assert np.all(np.abs(plant.coil_k_scale - 1.0) <= 0.1 + 1e-12) and np.std(plant.coil_k_scale) > 0
    p2 = robust.plant_for(robust.Condition("r", {"coil_r_scale": 1.2, "mass_scale": 0.8, "noise_mm": 1.0}), s)
    np.testing.assert_allclose(p2.coil_r_each_ohm, 36.0)
    assert p2.ball_mass_kg == pytest.approx(0.64e-3) and p2.camera.noise_m == pytest.approx(1e-3)
    assert robust.plant_for(robust.Condition("p", {"scenario": "transport"}), load_scenario("2d")).payload_mass_kg > 0
    # another rig's plant runs at the nominal's timing: the 1 ms rig's transport is at 1 ms, 1000 fps
    fast = load_scenario("training/scenarios/2d_1ms.toml")
    tr = robust.plant_for(robust.Condition("p", {"scenario": "transport"}), fast)
    assert tr.payload_mass_kg > 0 and tr.control_period_s == 0.001 and tr.camera.fps == 1000.0
    assert tr.camera.latency_frames == fast.camera.latency_frames


def test_lift_off_starts_on_the_floor():
    s = load_scenario("2d")
    res = run_bench(s, "pid", switches=1, dwell_s=0.5, start="floor")
    assert res.pos_m[0, -1] == pytest.approx(s.workspace_lo_m[-1])
    assert np.all(res.current_a[0] == 0.0)


def test_weak_plant_is_flagged_infeasible():
    s = load_scenario("2d")
    cell = robust.run_condition(robust.Condition("weak", {"k_scale": 0.3}), s, s, "pid", [0], 1, 0.3, 1.0, None)
    assert not cell.feasible and cell.feasible_fraction < 1.0


def test_tiny_matrix_through_the_cli(tmp_path, capsys):
    cond = tmp_path / "c.toml"
    cond.write_text('[[condition]]\nname = "nominal"\n\n[[condition]]\nname = "k -20%"\nk_scale = 0.8\n\n'
                    '[[condition]]\nname = "3d only"\nnoise_mm = 1.0\ndims = [3]\n')
    rc = main(["bench", "robust", "--scenario", "2d", "--controller", "pid", "--conditions", str(cond), "--seeds", "1",
               "--switches", "1", "--dwell-s", "1.0", "--jobs", "2", "--out", str(tmp_path / "o")])
    out = capsys.readouterr().out
    assert rc == 0
    assert "worst cell: 2d pid:" in out and "wall time" in out
    assert "feasible cells" in out   # the goal line
    rows = list(csv.DictReader((tmp_path / "o" / "robust.csv").open()))
    assert [r["condition"] for r in rows] == ["nominal", "k -20%"]
    assert all(0.0 <= float(r["success"]) <= 1.0 and math.isfinite(float(r["rel_error"])) for r in rows)
    assert (tmp_path / "o" / "robust.png").stat().st_size > 1000

    # --update reruns one condition into that matrix: its row is replaced, the other kept as it was
    before = {r["condition"]: r for r in rows}
    rc = main(["bench", "robust", "--scenario", "2d", "--controller", "pid", "--conditions", str(cond), "--seeds", "1",
               "--switches", "1", "--dwell-s", "0.5", "--only", "k -20%", "--update", "--no-figure",
               "--out", str(tmp_path / "o")])
    out = capsys.readouterr().out
    assert rc == 0 and "replace theirs" in out
    after = {r["condition"]: r for r in csv.DictReader((tmp_path / "o" / "robust.csv").open())}
    assert list(after) == ["nominal", "k -20%"]
    assert after["nominal"] == before["nominal"]
    assert after["k -20%"]["wall_s"] != before["k -20%"]["wall_s"]   # rerun (half the dwell)
    # another controller's matrix, or no --only, is refused with what to do
    for argv, msg in ((["--controller", "model", "--only", "nominal"], "not scenario"), ([], "without --only")):
        rc = main(["bench", "robust", "--scenario", "2d", "--conditions", str(cond), "--seeds", "1", "--switches", "1",
                   "--update", "--out", str(tmp_path / "o"), *argv])
        err = capsys.readouterr().err
        assert rc == 2 and msg in err and "Traceback" not in err
    # so is a file that is not a matrix (binary, empty) or none at all, and the file is left as it was
    for name, content in (("bin", b"garbage\x00\x01\n"), ("empty", b""), ("none", None)):
        folder = tmp_path / name
        folder.mkdir()
        if content is not None:
            (folder / "robust.csv").write_bytes(content)
        rc = main(["bench", "robust", "--scenario", "2d", "--controller", "pid", "--conditions", str(cond),
                   "--only", "nominal", "--update", "--out", str(folder)])
        err = capsys.readouterr().err
        assert rc == 2 and "is not a robust.csv" in err and "Traceback" not in err
        assert (folder / "robust.csv").read_bytes() == content if content is not None else not any(folder.iterdir())


def test_goal_line_counts_feasible_cells_and_names_the_misses():
    cells = [
        robust.Cell("nominal", 20, 20, 0.02, 0.886, 0, 1.0, 1.0),
        robust.Cell("latency 3", 20, 20, 0.03, 0.848, 0, 1.0, 1.0),   # in band just short
        robust.Cell("noise 1 mm", 10, 20, 0.03, 0.90, 0, 1.0, 1.0),   # too few targets reached
        robust.Cell("k -20%", 18, 20, 0.03, 0.85, 0, 1.0, 1.0),       # exactly at the goal
        robust.Cell("1 g payload transport", 0, 0, 0.1, 0.984, 0, 1.0, 1.0),
        robust.Cell("too weak", 0, 20, 0.5, 0.0, 0, 0.8, 1.0),        # infeasible: not counted
    ]
    line = robust.goal_summary(cells)
    assert "met in 3 of 5 feasible cells (1 infeasible not counted)" in line
    assert line.endswith("missed latency 3 (20/20, 84.8 %), noise 1 mm (10/20, 90.0 %)")
    assert robust.goal_summary(cells[:1]).endswith("met in 1 of 1 feasible cells")
