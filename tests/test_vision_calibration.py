"""Calibration: fits recover the camera's true mapping, the file round-trips, bad files are
clear errors, and `pentabot calibrate` writes a usable file."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pentabot.cli import main
from pentabot.errors import ConfigError, PentabotError
from pentabot.host.calibration import (calibrate_with_balls, calibrate_with_marker, fit_calibration, fit_matrix,
                                       load_calibration, load_points, marker_points, project, save_calibration)
from pentabot.sil.sim_camera import SimCamera
from pentabot.sil.render_camera import lift_3d
from pentabot.model.scenario import load_scenario


@pytest.fixture(scope="module")
def rigs():
    out = {}
    for name in ("2d", "3d"):
        s = load_scenario(name)
        cam = SimCamera(s, seed=11)
        out[name] = (s, cam, calibrate_with_balls(cam, s))
    return out


def random_positions(s, n, seed=0):
    rng = np.random.default_rng(seed)
    return s.workspace_center_m + (rng.random((n, s.dim)) - 0.5) * s.workspace_size_m


@pytest.mark.parametrize("rig", ["2d", "3d"])
def test_fitted_mapping_matches_the_true_camera(rigs, rig):
    s, cam, cal = rigs[rig]
    pts = random_positions(s, 50)
    for i, view in enumerate(cam.geometry.views):
        truth, _ = view.project(lift_3d(pts))
        assert np.abs(cal.world_to_pixel(pts, i) - truth).max() < 0.1   # pixels
    # and back: pixels of the true projection -> the position, to a few micrometres
    for p in pts[:10]:
        px = [tuple(v.project(lift_3d(p))[0][0]) for v in cam.geometry.views]
        assert np.abs(cal.pixel_to_world(px) - p).max() < 2e-5


def test_exact_points_give_an_exact_fit():
    rng = np.random.default_rng(1)
    p_true = np.array([[1500.0, 10.0, 320.0, 5.0], [5.0, -1480.0, 240.0, 3.0], [0.01, 0.02, 1.0, 0.3]])
    world = rng.random((12, 3)) * 0.03
    m = fit_matrix(world, project(p_true, world))
    assert np.allclose(project(m, world), project(p_true, world), atol=1e-6)
    with pytest.raises(PentabotError, match="degenerate"):
        fit_matrix(np.c_[world[:, :2], np.zeros(12)], project(p_true, world))   # all on one plane
    with pytest.raises(PentabotError, match=">= 4 point pairs"):
        fit_matrix(world[:3, :2], project(p_true, world[:3]))


def test_3d_needs_both_views(rigs):
    s, cam, cal = rigs["3d"]
    p = s.workspace_center_m
    px = [tuple(v.project(lift_3d(p))[0][0]) for v in cam.geometry.views]
    assert cal.pixel_to_world([px[0], None]) is None
    assert cal.pixel_to_world(px) is not None


@pytest.mark.parametrize("rig", ["2d", "3d"])
def test_round_trip_through_the_file(rigs, rig, tmp_path):
    s, _, cal = rigs[rig]
    path = save_calibration(cal, tmp_path / "sub" / "calib.json")
    back = load_calibration(path)
    assert back.dim == cal.dim and back.image_size == cal.image_size and back.scenario == s.name
    for a, b in zip(cal.views, back.views, strict=True):
        assert np.array_equal(a.matrix, b.matrix)
        assert a.search_region == b.search_region and a.ball_radius_px == b.ball_radius_px
    pts = random_positions(s, 5, seed=2)
    for i in range(len(cal.views)):
        assert np.array_equal(cal.world_to_pixel(pts, i), back.world_to_pixel(pts, i))


def _corrupt(data, key_path, value):
    d = json.loads(json.dumps(data))
    node = d
    for k in key_path[:-1]:
        node = node[k]
    if value is KeyError:
        del node[key_path[-1]]
    else:
        node[key_path[-1]] = value
    return d


@pytest.mark.parametrize("key_path, value, message", [
    (("format",), "something-else", "'format'"),
    (("version",), 99, "'version'"),
    (("dim",), KeyError, "missing required key 'dim'"),
    (("image_size",), [640], "'image_size'"),
    (("views",), [], "'views' must have 1 entry"),
    (("views", 0, "matrix"), [[1, 0], [0, 1]], r"'views\[0\].matrix' must be 3x3"),
    (("views", 0, "matrix"), [[1, 0, 0], [0, 1, 0], [0, 0, 0]], "singular"),
    (("views", 0, "matrix"), [[1, 0, 0], [0, "x", 0], [0, 0, 1]], "matrix of numbers"),
    (("views", 0, "search_region"), [600, 0, 100, 100], "search_region"),
    (("views", 0, "ball_radius_px"), -3.0, "ball_radius_px"),
    (("views", 0, "bogus"), 1, r"unknown key 'views\[0\].bogus'"),
])
def test_bad_calibration_files_are_clear_errors(rigs, tmp_path, key_path, value, message):
    data = rigs["2d"][2].to_dict()
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(_corrupt(data, key_path, value)))
    with pytest.raises(ConfigError, match=message):
        load_calibration(path)


def test_missing_and_corrupt_files(tmp_path):
    with pytest.raises(ConfigError, match="calibration file not found"):
        load_calibration(tmp_path / "nope.json")
    p = tmp_path / "trunc.json"
    p.write_text('{"format": "pentabot-calibration", "views": [')
    with pytest.raises(ConfigError, match="invalid JSON at line 1"):
        load_calibration(p)
    p.write_bytes(bytes(range(256)))
    with pytest.raises(ConfigError, match="is a binary file, not text"):
        load_calibration(p)
    p.write_text("[1, 2]")
    with pytest.raises(ConfigError, match="JSON object"):
        load_calibration(p)


def test_calibration_for_another_rig_or_size_is_refused(rigs):
    s2, _, cal2 = rigs["2d"]
    s3 = rigs["3d"][0]
    with pytest.raises(PentabotError, match="2D rig but scenario '3d' is 3D"):
        cal2.check_matches(s3)
    with pytest.raises(PentabotError, match="the camera gives 800x600"):
        cal2.check_matches(s2, (800, 600))


def test_marker_calibration_recovers_the_plane(rigs):
    s, cam, _ = rigs["2d"]
    pts = marker_points(s, 5, 7, 0.008)
    cal = calibrate_with_marker(cam.render_marker(pts, 0.0016), s, 5, 7, 0.008)
    view = cam.geometry.views[0]
    probe = random_positions(s, 30, seed=4)
    truth, _ = view.project(lift_3d(probe))
    assert np.abs(cal.world_to_pixel(probe) - truth).max() < 0.2
    with pytest.raises(PentabotError, match="more dots than 4x6"):
        calibrate_with_marker(cam.render_marker(pts, 0.0016), s, 4, 6, 0.008)


def test_points_file_fit(rigs, tmp_path):
    s, cam, _ = rigs["3d"]
    rng = np.random.default_rng(5)
    world = s.workspace_center_m + (rng.random((10, 3)) - 0.5) * s.workspace_size_m
    points = [{"view": i, "pixel": v.project(lift_3d(w))[0][0].tolist(), "world_m": w.tolist()}
              for w in world for i, v in enumerate(cam.geometry.views)]
    f = tmp_path / "points.json"
    f.write_text(json.dumps({"points": points}))
    cal = fit_calibration(s, (640, 480), load_points(f, 3))
    p = s.workspace_center_m + [0.004, -0.006, 0.002]
    px = [tuple(v.project(lift_3d(p))[0][0]) for v in cam.geometry.views]
    assert np.abs(cal.pixel_to_world(px) - p).max() < 1e-6
    f.write_text(json.dumps({"points": [{"pixel": [1, 2], "world_m": [0.0, 0.0]}]}))
    with pytest.raises(ConfigError, match="world_m with 3 numbers"):
        load_points(f, 3)
    f.write_text("{}")
    with pytest.raises(ConfigError, match="expected"):
        load_points(f, 3)


def test_calibrate_command_writes_a_loadable_file(tmp_path, capsys):
    out = tmp_path / "c.json"
    assert main(["calibrate", "--camera", "sim", "--scenario", "2d", "--out", str(out), "--check", "30"]) == 0
    text = capsys.readouterr().out
    assert "check on 30 random positions" in text
    cal = load_calibration(out)
    assert cal.dim == 2 and cal.method == "balls"
    assert main(["calibrate", "--camera", "sim", "--scenario", "2d", "--method", "marker",
                 "--out", str(tmp_path / "m.json"), "--check", "0"]) == 0
    assert load_calibration(tmp_path / "m.json").method == "marker"
    # user errors: message, exit 2, no traceback
    assert main(["calibrate", "--camera", "0", "--method", "balls", "--out", str(out)]) == 2
    assert "needs --camera sim" in capsys.readouterr().err
    assert main(["calibrate", "--camera", str(tmp_path / "none.mp4"), "--out", str(out)]) == 2
    assert "not found" in capsys.readouterr().err


def test_3d_triangulation_in_floats_equals_the_numpy_reference(rigs):
    """pixel_to_world's per-frame path (normal equations in plain floats, Cramer's rule) gives
    the numpy least-squares solution to rounding, over the whole image, and refuses a singular system."""
    from pentabot.host.calibration import _triangulate, triangulate_reference

    cal = rigs["3d"][2]
    p = np.stack([v.matrix for v in cal.views])
    rng = np.random.default_rng(7)
    for _ in range(200):
        uv = rng.uniform(0, 640, (2, 2))
        want = triangulate_reference(p, uv)
        np.testing.assert_allclose(_triangulate(p.tolist(), uv.tolist()), want, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(cal.pixel_to_world([tuple(uv[0]), tuple(uv[1])]), want, rtol=1e-12, atol=1e-15)
    zero = np.zeros((3, 4)).tolist()
    with pytest.raises(np.linalg.LinAlgError):
        _triangulate([zero, zero], [(100.0, 100.0), (100.0, 100.0)])
