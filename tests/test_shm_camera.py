"""Frames in shared memory (`--camera shm:PATH`): the newest published frame with its exposure
stamp, clear errors for a wrong size, no publisher, or a publisher that stopped."""

from __future__ import annotations

import time

import numpy as np
import pytest

from pentabot.errors import PentabotError
from pentabot.host.shm_camera import SharedFrameCamera, SharedFrameWriter
from pentabot.sil.sim_camera import open_camera


def image(i: int, size=(64, 48)) -> np.ndarray:
    rng = np.random.default_rng(i)
    return rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)


def test_the_reader_gets_the_newest_frame_with_its_stamps(tmp_path):
    path = tmp_path / "frames"
    w = SharedFrameWriter(path, (64, 48), n_slots=3, frame_period_s=0.01)
    cam = open_camera(f"shm:{path}", size=(64, 48))
    assert isinstance(cam, SharedFrameCamera)
    with cam:
        assert cam.frame_period_s == 0.01
        for i in range(7):   # more frames than slots: the ring wraps
            w.publish(image(i), t_exposure_s=100.0 + i, index=i, truth_m=np.array([0.01 * i, -0.02]))
        f = cam.read()
        assert f.index == 6 and f.t_capture_s == 106.0
        np.testing.assert_array_equal(f.image, image(6))
        assert f.truth_m is not None
        np.testing.assert_allclose(f.truth_m, [0.06, -0.02])
        again = cam.read()
        assert again.index == 6                              # no new frame: the same one again
        w.publish(image(7), t_exposure_s=107.0, index=7)
        f = cam.read()
        assert f.index == 7 and f.truth_m is None
        np.testing.assert_array_equal(f.image, image(7))
        f.image[:] = 0                                       # a copy: the buffer is not touched
        np.testing.assert_array_equal(cam.read().image, image(7))
    w.close()
    assert not path.exists()


def test_a_buffer_of_another_size_is_refused_naming_both(tmp_path):
    w = SharedFrameWriter(tmp_path / "f", (64, 48))
    with pytest.raises(PentabotError, match=r"64x48 frames.*expected 640x480.*--camera-size 64x48"):
        SharedFrameCamera(tmp_path / "f", (640, 480)).open()
    w.close()


def test_no_publisher_and_a_stopped_publisher_are_errors(tmp_path):
    with pytest.raises(PentabotError, match="does not exist: start the program"):
        SharedFrameCamera(tmp_path / "none", (64, 48), timeout_s=0.05).open()
    w = SharedFrameWriter(tmp_path / "f", (64, 48))
    cam = SharedFrameCamera(tmp_path / "f", (64, 48), timeout_s=0.1)
    cam.open()
    with pytest.raises(PentabotError, match="no frame after 0.1 s"):
        cam.read()
    w.publish(image(0), 1.0, 0)
    cam.read()
    time.sleep(0.15)
    with pytest.raises(PentabotError, match="publisher stopped"):
        cam.read()
    cam.close()
    w.close()


def test_wait_frame_sleeps_until_a_new_frame_is_published(tmp_path):
    """The loop synced to frame arrival: wait_frame returns a frame not read yet, once it is out
    (woken through the notification FIFO), takes a frame that came early only at not_before,
    and returns None when none comes by the deadline."""
    import threading

    from pentabot.host.shm_camera import notify_path

    path = tmp_path / "frames"
    w = SharedFrameWriter(path, (64, 48), frame_period_s=0.01)
    assert notify_path(path).exists()
    with SharedFrameCamera(path, (64, 48)) as cam:
        w.publish(image(0), t_exposure_s=1.0, index=0)
        f0 = cam.wait_frame(None, 0.0, time.perf_counter() + 1.0)
        assert f0 is not None and f0.index == 0
        t = time.perf_counter()
        assert cam.wait_frame(0, 0.0, t + 0.05) is None          # nothing new: None at the deadline
        assert time.perf_counter() - t >= 0.05
        timer = threading.Timer(0.05, lambda: w.publish(image(1), t_exposure_s=2.0, index=1))
        timer.start()
        f1 = cam.wait_frame(0, 0.0, time.perf_counter() + 2.0)
        timer.join()
        assert f1 is not None and f1.index == 1
        np.testing.assert_array_equal(f1.image, image(1))
        w.publish(image(2), t_exposure_s=3.0, index=2)           # early: taken at not_before
        t = time.perf_counter()
        f2 = cam.wait_frame(1, t + 0.03, t + 1.0)
        assert f2 is not None and f2.index == 2 and time.perf_counter() - t >= 0.03
    w.close()
    assert not notify_path(path).exists()
