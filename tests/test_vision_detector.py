"""Ball detector: accuracy against the simulator's truth (mm RMS, after calibration), the
tracking window, lost ball, distractors, background model, bright ball, frame size."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pentabot.errors import PentabotError
from pentabot.host.calibration import calibrate_with_balls
from pentabot.sil.sim_camera import SimCamera
from pentabot.host.detector import BallDetector, DetectorSettings, FrameDetector
from pentabot.bench.vision import bench_one
from pentabot.model.scenario import load_scenario

# The stated accuracy bound (mm RMS of the 3-D/2-D position error) the vision must meet.
ACCURACY_BOUND_MM = 0.3


@pytest.mark.parametrize("rig", ["2d", "3d"])
@pytest.mark.parametrize("condition", ["default", "harsh"])
def test_position_accuracy_against_ground_truth(rig, condition):
    r = bench_one(rig, condition, frames=120, seed=3)
    assert r.lost == 0
    assert r.rms_total_mm < ACCURACY_BOUND_MM
    assert r.max_mm < 3 * ACCURACY_BOUND_MM


@pytest.fixture(scope="module")
def rig2d():
    s = load_scenario("2d")
    cam = SimCamera(s, seed=4)
    return s, cam, calibrate_with_balls(cam, s)


def test_subpixel_centre_matches_the_rendered_ball(rig2d):
    s, cam, cal = rig2d
    det = FrameDetector.from_calibration(cal)
    rng = np.random.default_rng(0)
    errs = []
    for _ in range(40):
        pos = s.workspace_center_m + (rng.random(2) - 0.5) * s.workspace_size_m
        u, v, _ = cam.renderer.ball_pixels(pos)[0]
        det.reset()
        d = det.detect(cam.grab(pos, 0.0).image)[0]
        errs.append([d.u_px - u, d.v_px - v])
    assert np.sqrt(np.mean(np.square(errs))) < 0.1   # pixels: well below one


def test_tracking_window_follows_and_reacquires_after_a_jump(rig2d):
    s, cam, cal = rig2d
    det = FrameDetector.from_calibration(cal)
    c = s.workspace_center_m
    first = det.detect(cam.grab(c, 0.0).image)[0]
    assert first.found and not first.tracked
    moved = det.detect(cam.grab(c + [0.001, 0.0005], 0.01).image)[0]
    assert moved.found and moved.tracked
    # a jump far outside the window: the tracker misses, the full-view search finds it again
    far = c + [-0.025, -0.015]
    jumped = det.detect(cam.grab(far, 0.02).image)[0]
    u, v, _ = cam.renderer.ball_pixels(far)[0]
    assert jumped.found and not jumped.tracked
    assert abs(jumped.u_px - u) < 0.2 and abs(jumped.v_px - v) < 0.2


def test_no_ball_is_reported_lost(rig2d):
    s, cam, cal = rig2d
    det = FrameDetector.from_calibration(cal)
    assert det.detect(cam.grab(s.workspace_center_m, 0.0).image)[0].found
    d = det.detect(cam.grab(None, 0.01).image)[0]
    assert not d.found and np.isnan(d.u_px)


def test_dark_distractors_are_not_taken_for_the_ball(rig2d):
    s, cam, cal = rig2d
    det = FrameDetector.from_calibration(cal)
    img = cam.grab(None, 0.0).image.copy()
    cv2.line(img, (150, 200), (500, 210), (30, 30, 30), 4)          # a cable / an edge
    cv2.rectangle(img, (200, 100), (320, 180), (30, 30, 30), -1)     # a big dark patch
    cv2.circle(img, (450, 300), 3, (30, 30, 30), -1)                 # a speck
    assert not det.detect(img)[0].found
    # the ball is still picked among them
    pos = s.workspace_center_m + [0.015, -0.01]
    img2 = cam.grab(pos, 0.0).image.copy()
    cv2.line(img2, (150, 120), (500, 130), (30, 30, 30), 4)
    det.reset()
    d = det.detect(img2)[0]
    u, v, _ = cam.renderer.ball_pixels(pos)[0]
    assert d.found and abs(d.u_px - u) < 0.3 and abs(d.v_px - v) < 0.3


def test_background_model_and_bright_ball():
    s = load_scenario("2d")
    pos = s.workspace_center_m + [-0.01, 0.008]
    # background difference ignores a dark object that is part of the scene
    cam = SimCamera(s, seed=5)
    bg = cam.grab(None, 0.0).image.copy()
    cv2.circle(bg, (320, 260), 16, (30, 30, 30), -1)          # a ball-sized dark mark on the box
    frame = cam.grab(pos, 0.0).image.copy()
    cv2.circle(frame, (320, 260), 16, (30, 30, 30), -1)
    u, v, r = cam.renderer.ball_pixels(pos)[0]
    plain = BallDetector((0, 0, 640, 480), DetectorSettings(radius_px=r))
    with_bg = BallDetector((0, 0, 640, 480), DetectorSettings(radius_px=r), background=bg)
    d = with_bg.detect(frame)
    assert d.found and abs(d.u_px - u) < 0.3 and abs(d.v_px - v) < 0.3
    assert plain.detect(frame).found   # (it finds one of the two; the model removes the doubt)
    # a bright ball on a dark backdrop
    bright = SimCamera(s, seed=6, bright_ball=True)
    det = BallDetector((0, 0, 640, 480), DetectorSettings(radius_px=r, dark_ball=False))
    d = det.detect(bright.grab(pos, 0.0).image)
    assert d.found and abs(d.u_px - u) < 0.3 and abs(d.v_px - v) < 0.3


def test_wrong_frame_size_is_a_clear_error(rig2d):
    _, _, cal = rig2d
    det = FrameDetector.from_calibration(cal)
    with pytest.raises(PentabotError, match="320x240 but the calibration is for 640x480"):
        det.detect(np.zeros((240, 320, 3), np.uint8))
    with pytest.raises(PentabotError, match="empty"):
        BallDetector((0, 0, 0, 10))


def test_a_moving_ball_stays_in_the_small_window_and_a_lost_one_is_found_again(rig2d):
    """The tracking window is 1.5 radii + 6 px either side (small: each row read is a cache miss);
    a ball moving steadily (3 px a frame) is found in it every frame, never by the full-view
    search; after frames without it, the full-view search finds it again, then tracks."""
    s, cam, cal = rig2d
    det = FrameDetector.from_calibration(cal)
    bd = det.detectors[0]
    assert bd._half == int(np.ceil(1.5 * cal.views[0].ball_radius_px + 6))
    c = s.workspace_center_m
    track = [c + np.array([0.0007, -0.0004]) * k for k in range(20)]
    found = [det.detect(cam.grab(p, 0.01 * k).image)[0] for k, p in enumerate(track)]
    assert all(d.found for d in found)
    assert not found[0].tracked and all(d.tracked for d in found[1:])
    for d, p in zip(found, track, strict=True):
        u, v, _ = cam.renderer.ball_pixels(p)[0]
        assert abs(d.u_px - u) < 0.2 and abs(d.v_px - v) < 0.2
    for k in range(3):
        assert not det.detect(cam.grab(None, 0.2 + 0.01 * k).image)[0].found
    back = [det.detect(cam.grab(c, 0.3 + 0.01 * k).image)[0] for k in range(3)]
    assert all(d.found for d in back) and not back[0].tracked and back[1].tracked and back[2].tracked


def test_the_window_median_is_the_partitioned_middle_and_leaves_the_image_alone():
    """_median_u8 (a copy partitioned in place) gives np.partition's middle element, the
    reference it replaced, for strided samples and contiguous ones, and never moves a pixel."""
    from pentabot.host.detector import _median_u8

    rng = np.random.default_rng(3)
    for shape in [(61, 61), (55, 57), (3, 3), (4, 4), (1, 1), (2, 9)]:
        img = rng.integers(0, 256, shape, dtype=np.uint8)
        for a in (a for a in (img, img[::4, ::4], img[1::3, ::2]) if a.size):
            before = img.copy()
            flat = a.ravel()
            want = float(np.partition(flat, flat.size // 2)[flat.size // 2])
            assert _median_u8(a) == want
            np.testing.assert_array_equal(img, before)


def test_the_soft_weight_table_equals_the_opencv_operations():
    """cv2.LUT through the cached table gives exactly the three OpenCV operations it replaces."""
    from pentabot.host.detector import _soft_weight_table, soft_weight

    rng = np.random.default_rng(0)
    for _ in range(200):
        gray = rng.integers(0, 256, (37, 41), dtype=np.uint8)
        level = float(rng.integers(20, 256))
        start, span = float(np.floor(level - 0.15 * level)), 0.35 * level
        np.testing.assert_array_equal(cv2.LUT(gray, _soft_weight_table(start, span)), soft_weight(gray, start, span))
