"""The training envs observe through the host's estimator (pentabot.model.estimator): for the same
detections, the env's observation is what the host's one-track path (StateEstimator: make_tracker +
BallTracker.update_one, or VelocityEstimator.update_one with camera.tracker = false, then
ObservationBuilder.push_one) gives, per env, with per-env cameras (noise, latency, drops, false
detections) and per-env resets; a policy's recorded estimator decides what the bench feeds it."""

from __future__ import annotations

import numpy as np
import pytest

from pentabot.model.estimator import VelocityEstimator, estimator_kind, make_tracker
from pentabot.model.observation import ObservationBuilder
from pentabot.model.scenario import load_scenario
from pentabot.sim.batch import BatchSim

CAMERA_DOMAIN = {"noise_max_mm": 1.0, "latency_max_frames": 3.0, "drop_max": 0.2, "outlier_max": 0.1}


class _Host:
    """The host's estimation for one ball, as pentabot.host.estimator.StateEstimator does it on
    metric detections: the first detection starts the track at rest, later new frames update it."""

    def __init__(self, scenario):
        self.scenario = scenario
        self.tracker = make_tracker(scenario, 1)
        smoothing = float(scenario.camera.velocity_smoothing)
        self.fd = VelocityEstimator(1, scenario.dim, smoothing=smoothing)
        self.builder = ObservationBuilder(scenario)
        self.reset()

    def reset(self) -> None:
        self.started = False
        self.builder.reset(1)

    def frame(self, det_m: np.ndarray, t_s: float) -> None:
        if not self.started:
            self.fd.reset(None, det_m[None], t_s, 0.0)
            if self.tracker is not None:
                self.tracker.reset(None, det_m[None], t_s, 0.0)
            self.pos, self.vel, self.t = det_m.copy(), np.zeros(self.scenario.dim), t_s
            self.started = True
        elif self.tracker is not None:
            self.pos, self.vel = self.tracker.update_one(det_m, t_s)
            self.t = t_s
        else:
            self.vel = self.fd.update_one(det_m, t_s)
            self.pos, self.t = det_m.copy(), t_s

    def observation(self, prev_action: np.ndarray, target_m: np.ndarray) -> np.ndarray:
        return self.builder.push_one(self.pos, self.vel, self.t, prev_action, target_m)


@pytest.mark.parametrize("tracker", [True, False])
@pytest.mark.parametrize("name", ["2d", "3d"])
def test_env_observation_is_the_hosts_estimate_of_the_same_detections(name, tracker):
    s = load_scenario(name).with_overrides(camera__tracker=tracker)
    n = 6
    sim = BatchSim(s, n, seed=3, domain=CAMERA_DOMAIN)
    assert (sim.camera.tracker is not None) == tracker
    hosts = [_Host(s) for _ in range(n)]
    rng = np.random.default_rng(0)
    obs = sim.reset()
    cam = sim.camera

    def start(i: int) -> None:
        hosts[i].reset()
        hosts[i].frame(cam.pos_m[i].copy(), float(cam.frame_t_s[i]))

    for i in range(n):
        start(i)
    hold = sim.prev_action.copy()
    outliers = rejected = 0
    for k in range(300):
        if k in (90, 200):   # per-env resets mid-run (what the VecEnv's auto-reset does)
            idx = np.array([1, 4]) if k == 90 else np.array([0])
            obs[idx] = sim.reset_envs(idx)
            for i in idx:
                start(int(i))
            hold[idx] = sim.prev_action[idx]
        prev = sim.prev_action.copy()
        for i in range(n):
            want = hosts[i].observation(prev[i], sim.targets.target_m[i])
            np.testing.assert_allclose(obs[i], want, rtol=1e-5, atol=1e-6, err_msg=f"step {k} env {i}")
        action = np.clip(hold + rng.normal(0.0, 0.02, hold.shape), -1, 1)
        frame_t, det = cam.frame_t_s.copy(), cam.pos_m.copy()
        obs, _, _, _ = sim.step(action)
        # a new frame: a new detection (the noise moves every one) or time stamp; a dropped one is neither
        new = (cam.frame_t_s != frame_t) | np.any(cam.pos_m != det, axis=1)
        for i in np.flatnonzero(new):
            hosts[i].frame(cam.pos_m[i].copy(), float(cam.frame_t_s[i]))
        for i in range(n):
            h = hosts[i]
            np.testing.assert_allclose(cam.est_pos_m[i], h.pos, rtol=0, atol=1e-12)
            np.testing.assert_allclose(cam.est_vel_m_s[i], h.vel, rtol=0, atol=1e-8)
        outliers += int(np.any(np.abs(cam.pos_m - sim.physics.pos_m) > 5e-3, axis=1).sum())
        if cam.tracker is not None:
            rejected = int(cam.tracker.rejected_total.sum())
    assert outliers > 3  # the cameras did corrupt frames, so the gate was exercised
    if tracker:
        assert rejected > 0
        # the tracker rejects the false detections: its estimate stays near the ball
        assert np.max(np.abs(cam.est_pos_m - sim.physics.pos_m)) < 5e-3
    else:
        np.testing.assert_array_equal(cam.est_pos_m, cam.pos_m)


def test_a_policys_recorded_estimator_wins_over_the_scenario():
    s = load_scenario("2d")
    raw_scn = s.with_overrides(camera__tracker=False)

    class Policy:
        def __init__(self, kind):
            self.trained_estimator = kind

    assert estimator_kind(s) == "tracker" and estimator_kind(raw_scn) == "raw"
    assert make_tracker(raw_scn, 1, Policy("tracker")) is not None
    assert make_tracker(s, 1, Policy("raw")) is None
    assert estimator_kind(raw_scn, Policy(None)) == "raw"   # no record: the scenario decides, as before
    four = make_tracker(s, 4)
    assert four is not None and four.n == 4
