"""State estimation from rendered frames: position, velocity (the simulator's estimator),
time stamps, lost frames, the observation through the simulator's builder, the pipeline."""

from __future__ import annotations

import numpy as np
import pytest

from pentabot.host.calibration import calibrate_with_balls
from pentabot.sil.sim_camera import SimCamera
from pentabot.host.detector import FrameDetector
from pentabot.host.estimator import StateEstimator, VisionPipeline
from pentabot.model.observation import ObservationBuilder
from pentabot.model.scenario import load_scenario


@pytest.fixture(scope="module", params=["2d", "3d"])
def rig(request):
    s = load_scenario(request.param)
    cam = SimCamera(s, seed=21)
    return s, cam, calibrate_with_balls(cam, s)


def test_constant_velocity_is_estimated_from_frames(rig):
    s, cam, cal = rig
    det, est = FrameDetector.from_calibration(cal), StateEstimator(s, cal)
    v_true = np.linspace(0.04, -0.03, s.dim)          # m/s
    p0 = s.workspace_center_m - 5 * 0.01 * v_true
    e = None
    for k in range(10):
        t = 0.01 * k
        e = est.update(det.detect(cam.grab(p0 + v_true * t, t).image), t)
        assert e.valid and e.t_s == t
    assert e is not None
    assert np.abs(e.pos_m - (p0 + v_true * 0.09)).max() < 1e-4
    # finite difference of positions good to ~0.01 mm over 10 ms: about 1 mm/s
    assert np.abs(e.vel_m_s - v_true).max() < 3e-3


def test_lost_frames_are_counted_and_the_track_recovers(rig):
    s, cam, cal = rig
    det, est = FrameDetector.from_calibration(cal), StateEstimator(s, cal)
    c = s.workspace_center_m
    good = est.update(det.detect(cam.grab(c, 0.0).image), 0.0)
    assert good.valid and good.lost_frames == 0
    for k in range(1, 4):
        e = est.update(det.detect(cam.grab(None, 0.01 * k).image), 0.01 * k)
        assert not e.valid and e.lost_frames == k
        assert np.array_equal(e.pos_m, good.pos_m)      # holds the last good position
    back = est.update(det.detect(cam.grab(c, 0.04).image), 0.04)
    assert back.valid and back.lost_frames == 0 and np.abs(back.vel_m_s).max() < 1e-3


def test_observation_comes_from_the_simulators_builder(rig):
    s, cam, cal = rig
    det, est = FrameDetector.from_calibration(cal), StateEstimator(s, cal)
    builder = ObservationBuilder(s)
    pos = s.workspace_center_m + 0.003
    e = est.update(det.detect(cam.grab(pos, 0.0).image), 0.0)
    target = s.workspace_center_m
    obs = est.observation(builder, e, np.zeros(s.n_coils), target)
    ref = ObservationBuilder(s)
    expected = ref.push(e.pos_m[None], e.vel_m_s[None], np.array([0.0]), np.zeros((1, s.n_coils)), target[None])[0]
    assert obs.shape == (builder.obs_dim,) and np.array_equal(obs, expected)
    # the position part is the normalized truth to within the vision's error
    assert np.abs(obs[:s.dim] - (pos - s.workspace_center_m) / s.workspace_half_m).max() < 0.01


def test_pipeline_measures_through_the_camera(rig):
    s, _, cal = rig
    state = {"pos": s.workspace_center_m.copy(), "t": 0.0}
    cam = SimCamera(s, seed=22, state_fn=lambda: (state["pos"], state["t"]))
    vision = VisionPipeline(cam, cal, s)
    m = None
    for k in range(5):
        state["pos"] = s.workspace_center_m + 0.001 * k
        state["t"] = 0.01 * k
        m = vision.measure()
    assert m is not None
    assert m.valid and m.t_s == pytest.approx(0.04)
    assert np.abs(m.pos_m - state["pos"]).max() < 1e-4
    assert np.abs(m.vel_m_s - 0.1).max() < 0.005
    assert m.t_capture <= m.t_detect <= m.t_estimate
    state["pos"] = None
    assert not vision.measure().valid


def test_pipeline_does_not_reprocess_a_frame_it_has_seen(rig):
    s, _, cal = rig
    state = {"pos": s.workspace_center_m.copy(), "t": 0.0}
    cam = SimCamera(s, seed=23, fps=100.0, state_fn=lambda: (state["pos"], state["t"]))
    vision = VisionPipeline(cam, cal, s)
    stamps, m = [], None
    for k in range(25):                      # a 1 ms loop, a 100 fps camera
        state["t"] = 0.001 * k
        state["pos"] = s.workspace_center_m + np.r_[2e-4 * k, np.zeros(s.dim - 1)]
        m = vision.measure()
        stamps.append(m.t_s)
    assert m is not None
    assert stamps[:10] == [0.0] * 10 and stamps[10:20] == [0.01] * 10 and stamps[20] == pytest.approx(0.02)
    # 2e-4 m per ms, from rest two frames ago: the tracker's alpha-beta step response overshoots a little
    assert m.valid and abs(m.vel_m_s[0] - 0.2) < 0.05
