"""Camera sources: OpenCV on a real video file, clear errors for bad cameras, and the simulated
camera's rendering, latency and arguments."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pentabot.errors import PentabotError
from pentabot.host.camera import OpenCvCamera, parse_size
from pentabot.sil.sim_camera import SimCamera, open_camera
from pentabot.model.scenario import load_scenario


def write_video(path, frames, fps=25.0):
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), fps, (w, h))
    assert writer.isOpened()
    for f in frames:
        writer.write(f)
    writer.release()


@pytest.fixture(scope="module")
def scen2d():
    return load_scenario("2d")


@pytest.fixture
def ball_video(tmp_path, scen2d):
    """A 6-frame video of the simulated ball moving right, written with cv2.VideoWriter."""
    cam = SimCamera(scen2d, seed=0)
    c = scen2d.workspace_center_m
    xs = c[0] + np.linspace(-0.02, 0.02, 6)
    frames = [cam.grab(np.array([x, c[1]]), 0.0).image for x in xs]
    path = tmp_path / "ball.avi"
    write_video(path, frames)
    return path, cam, xs


def test_opencv_camera_reads_a_video_file_frame_by_frame(ball_video):
    path, sim, xs = ball_video
    with OpenCvCamera(str(path)) as cam:
        frames = [cam.read() for _ in range(6)]
        with pytest.raises(PentabotError, match="gave no frame .end of the file"):
            cam.read()
    assert [f.index for f in frames] == list(range(6))
    assert all(f.image.shape == (480, 640, 3) and f.image.dtype == np.uint8 for f in frames)
    # stamped with the video's clock (25 fps)
    assert np.allclose([f.t_capture_s for f in frames], np.arange(6) / 25.0)
    # the ball is where it was drawn: darkest column near the projected centre, moving right
    us = []
    for f, x in zip(frames, xs, strict=True):
        u, v, _ = sim.renderer.ball_pixels(np.array([x, -0.075]))[0]
        gray = cv2.cvtColor(f.image, cv2.COLOR_BGR2GRAY).astype(float)
        cols = np.flatnonzero(gray[int(round(v))] < 120)   # the dark ball's chord on its row
        us.append(float(cols.mean()))
        assert abs(us[-1] - u) < 1.0
    assert us == sorted(us)


def test_opencv_camera_loops_a_file_when_asked(ball_video):
    path, _, _ = ball_video
    with OpenCvCamera(str(path), loop=True) as cam:
        idx = [cam.read().index for _ in range(9)]
    assert idx == list(range(9))


def test_wrong_frame_size_is_a_clear_error(ball_video):
    path, _, _ = ball_video
    with OpenCvCamera(str(path), size=(320, 240)) as cam, pytest.raises(
        PentabotError, match=r"640x480 frames .* expected 320x240"
    ):
        cam.read()


def test_missing_cameras_are_clear_errors(tmp_path):
    with pytest.raises(PentabotError, match="not found"):
        OpenCvCamera(str(tmp_path / "none.avi")).open()
    with pytest.raises(PentabotError, match="camera device 97 cannot be opened"):
        OpenCvCamera("97").open()
    junk = tmp_path / "junk.avi"
    junk.write_bytes(b"this is not a video" * 10)
    with pytest.raises(PentabotError, match="cannot be opened|gave no frame"):
        cam = OpenCvCamera(str(junk))
        cam.open()
        cam.read()
    with pytest.raises(PentabotError, match="not open"):
        OpenCvCamera("0").read()


def test_sim_camera_latency_delivers_older_frames_with_their_stamps(scen2d):
    cam = SimCamera(scen2d, seed=1, latency_frames=2)
    c = scen2d.workspace_center_m
    got = [cam.grab(c + [0.001 * k, 0.0], 0.01 * k) for k in range(5)]
    assert [f.t_capture_s for f in got] == pytest.approx([0.0, 0.0, 0.0, 0.01, 0.02])
    truth = got[4].truth_m
    assert truth is not None and truth[0] == pytest.approx(c[0] + 0.002)


def test_sim_camera_renders_3d_front_and_mirror_views(scen2d):
    s3 = load_scenario("3d")
    cam = SimCamera(s3, seed=2, noise=0.0)
    pos = s3.workspace_center_m + [0.01, -0.01, 0.005]
    img = cam.grab(pos, 0.0).image
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    (u0, v0, _), (u1, v1, _) = cam.renderer.ball_pixels(pos)
    assert u0 < 320 <= u1          # front view left half, mirror view right half
    assert gray[int(v0), int(u0)] < 90 and gray[int(v1), int(u1)] < 90
    assert np.median(gray) > 150   # the backdrop is light
    empty = cv2.cvtColor(cam.grab(None, 0.0).image, cv2.COLOR_BGR2GRAY)
    assert empty[int(v0), int(u0)] > 150


def test_sim_camera_rejects_bad_settings_and_state(scen2d):
    for kw in ({"noise": -1.0}, {"blur": float("nan")}, {"lighting": 0.0}, {"latency_frames": -1}):
        with pytest.raises(PentabotError):
            SimCamera(scen2d, **kw)  # pyright: ignore[reportArgumentType]  (one bad setting at a time)
    cam = SimCamera(scen2d)
    with pytest.raises(PentabotError, match="shape"):
        cam.grab(np.zeros(3), 0.0)
    with pytest.raises(PentabotError, match="state_fn"):
        cam.read()
    cam = open_camera("sim", scen2d, state_fn=lambda: (scen2d.workspace_center_m, 0.5))
    assert cam.read().t_capture_s == 0.5
    assert parse_size("320x240") == (320, 240)
    with pytest.raises(PentabotError, match="640x480"):
        parse_size("big")


def test_sim_camera_exposes_at_its_frame_rate_when_the_loop_is_faster(scen2d):
    cam = SimCamera.for_scenario(scen2d, seed=3)           # 100 fps, 1 frame late (scenario file)
    assert (cam.fps, cam.latency_frames) == (scen2d.camera.fps, scen2d.camera.latency_frames) == (100.0, 1)
    c = scen2d.workspace_center_m
    frames = [cam.grab(c + [1e-4 * k, 0.0], 0.001 * k) for k in range(35)]   # a 1 ms loop
    idx = [f.index for f in frames]
    # a new frame every 10 ms; each arrives one frame late, stamped with its exposure time
    assert idx[:10] == [0] * 10 and idx[10:20] == [0] * 10 and idx[20:30] == [1] * 10 and idx[30:] == [2] * 5
    assert frames[25].t_capture_s == pytest.approx(0.010)
    truth = frames[25].truth_m
    assert truth is not None and truth[0] == pytest.approx(c[0] + 1e-3)
    with pytest.raises(PentabotError, match="fps"):
        SimCamera(scen2d, fps=0.0)


def test_a_live_source_delivers_the_newest_frame_with_wall_clock_stamps(tmp_path, scen2d):
    """A video file read live (a grabber thread paced at its 100 fps) stands in for a camera:
    read() returns the newest frame of the one-frame buffer, not a queue of old ones."""
    import time

    frames = []
    for i in range(40):   # frame i shows a dark square at column 8 * i: its index is readable
        img = np.full((480, 640, 3), 200, np.uint8)
        img[200:240, 8 * i:8 * i + 8] = 0
        frames.append(img)
    path = tmp_path / "count.avi"
    write_video(path, frames, fps=100.0)

    def shown(frame):
        cols = np.flatnonzero(frame.image[220, :, 0] < 100)
        return int(cols.mean() // 8) if cols.size else -1

    cam = OpenCvCamera(str(path), live=True, loop=True)
    with cam:
        t0 = time.perf_counter()
        first = cam.read()
        assert first.t_capture_s >= t0 - 0.1 and first.t_capture_s <= time.perf_counter()
        again = cam.read()
        assert again.index >= first.index
        time.sleep(0.25)            # 25 frame periods: the buffer holds only the newest one
        later = cam.read()
        assert later.index >= first.index + 10
        assert later.t_capture_s > first.t_capture_s + 0.1
        assert time.perf_counter() - later.t_capture_s < 0.1   # fresh, not the next in a queue
        assert shown(later) == later.index % 40                # the image is that frame's
        assert cam.dropped_frames >= 5
    assert cam._grabber is None   # close() stopped the thread


def test_a_live_source_that_stops_raises_on_read(tmp_path):
    frames = [np.full((480, 640, 3), 100, np.uint8) for _ in range(3)]
    path = tmp_path / "short.avi"
    write_video(path, frames, fps=100.0)
    with OpenCvCamera(str(path), live=True, loop=False, timeout_s=0.3) as cam:
        cam.read()
        import time

        time.sleep(0.5)
        with pytest.raises(PentabotError, match="end of the file"):
            cam.read()


def test_a_live_source_of_the_wrong_size_is_refused_with_both_sizes(tmp_path):
    path = tmp_path / "small.avi"
    write_video(path, [np.zeros((240, 320, 3), np.uint8)] * 3, fps=50.0)
    with OpenCvCamera(str(path), live=True) as cam, pytest.raises(PentabotError, match="320x240.*640x480"):
        cam.read()


@pytest.mark.parametrize("name", ["2d", "3d"])
def test_the_ball_s_pixels_are_the_pinhole_projection_of_each_view(name):
    """Renderer.ball_pixels (plain floats, per frame) against PinholeView.project, its reference."""
    from pentabot.sil.render_camera import lift_3d

    scenario = load_scenario(name)
    cam = SimCamera(scenario, seed=0)
    rng = np.random.default_rng(3)
    for _ in range(5):
        pos = np.asarray(scenario.workspace_center_m) + rng.uniform(-0.4, 0.4, scenario.dim) * scenario.workspace_size_m
        got = cam.renderer.ball_pixels(pos)
        for view, (u, v, rad) in zip(cam.geometry.views, got, strict=True):
            uv, z = view.project(lift_3d(pos))
            assert (u, v) == pytest.approx(tuple(uv[0]), abs=1e-9)
            assert rad == pytest.approx(view.focal_px * cam.geometry.ball_radius_m / z[0], rel=1e-12)
