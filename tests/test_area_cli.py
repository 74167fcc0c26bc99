"""`pentabot area` end to end (quick grids): printed findings, figure and CSV, bad input."""

from __future__ import annotations

import csv

from pentabot.cli import main


def test_area_2d_quick_writes_figure_and_csv(tmp_path, capsys):
    rc = main(["area", "--scenario", "2d", "--quick", "--weight", "net", "--out", str(tmp_path), "--no-progress"])
    out = capsys.readouterr().out
    assert rc == 0
    assert out.count("PASS: paper finding") == 3 and "FAIL" not in out
    assert "100.0 % unstable" in out and "time of pentabot area" in out
    png = tmp_path / "area_2d.png"
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    with open(tmp_path / "area_2d.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert set(rows[0]) == {"x_m", "y_m", "polarity", "limit_a", "reachable", "min_current_a", "excluded"}
    n_pts = 21 * 21  # 0.3 m at 15 mm
    assert len(rows) == n_pts * 2 * 3
    centre = [r for r in rows if abs(float(r["x_m"])) < 1e-9 and abs(float(r["y_m"]) + 0.075) < 1e-9
              and r["polarity"] == "opposite" and r["limit_a"] == "2"]
    assert centre and centre[0]["reachable"] == "1" and 0 < float(centre[0]["min_current_a"]) <= 2


def test_area_3d_quick(tmp_path, capsys):
    rc = main(["area", "--scenario", "3d", "--quick", "--out", str(tmp_path), "--no-progress", "--limits", "1,2"])
    out = capsys.readouterr().out
    assert rc == 0 and "reachable volume (cm^3)" in out and "slice xz" in out
    assert (tmp_path / "area_3d_slices.png").stat().st_size > 10_000
    with open(tmp_path / "area_3d.csv") as fh:
        grids = {r["grid"] for r in csv.DictReader(fh)}
    assert grids == {"volume", "xz", "xy"}


def test_area_bad_limits_is_a_clear_error(tmp_path, capsys):
    assert main(["area", "--scenario", "2d", "--limits", "1,abc", "--out", str(tmp_path)]) == 2
    assert "--limits" in capsys.readouterr().err
    assert main(["area", "--scenario", "nonexistent", "--out", str(tmp_path)]) == 2
    assert "unknown scenario 'nonexistent'" in capsys.readouterr().err
