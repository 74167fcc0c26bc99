"""Domain randomization over the robustness bench's ranges (pentabot.sim.domain): every draw
stays inside its declared range, the payload never exceeds +20 % of the ball, and the per-env
camera delays, drops and corrupts frames as declared."""

from __future__ import annotations

import numpy as np
import pytest

from pentabot.errors import UsageError
from pentabot.model.scenario import load_scenario
from pentabot.sim.batch import BatchSim
from pentabot.sim.sensor import CameraModel
from pentabot.training.hyperparams import HYPERPARAMS_DIR, load_hyperparams


@pytest.mark.parametrize("name", ["2d", "3d"])
def test_draws_stay_in_the_shipped_ranges(name):
    s = load_scenario(name)
    domain = load_hyperparams(HYPERPARAMS_DIR / f"ppo_{name}_robust.yaml", "ppo")["domain"]
    sim = BatchSim(s, 2000, seed=1, domain=domain, obs_version=2)
    sim.reset()
    phys, kern = sim.physics, sim.physics._kernel
    k_rel = np.asarray(kern.k) / s.k
    assert 0.8 <= k_rel.min() < 0.82 and 1.18 < k_rel.max() <= 1.2
    at_ends = np.isclose(k_rel, 0.8) | np.isclose(k_rel, 1.2)  # corner_frac 0.4: the bench's cells are common
    assert 0.35 < at_ends.mean() < 0.45
    assert kern.gain_t is not None
    assert 0.9 <= kern.gain_t.min() < 0.91 and 1.09 < kern.gain_t.max() <= 1.1
    r_rel = s.supply_v / s.coil_r_ohm / np.asarray(phys.amp_per_duty)
    assert r_rel.min() >= 0.8 and r_rel.max() <= 1.2
    tau_rel = np.asarray(phys.tau_s) / (s.coil_l_h / s.coil_r_ohm) * r_rel
    assert tau_rel.min() >= 0.7 - 1e-9 and tau_rel.max() <= 1.3 + 1e-9
    # mass x [0.8, 1.2] plus a payload of at most 0.2 ball masses: never the transport's 1 g on a 0.8 g ball
    extra_weight_n = np.asarray(phys.weight_acc) / np.asarray(phys.inv_mass) - s.net_weight_n
    assert extra_weight_n.max() <= (0.2 * s.total_mass_kg + 0.2 * s.ball_mass_kg) * 9.81 + 1e-12
    assert extra_weight_n.max() < 0.5 * load_scenario("transport").payload_mass_kg * 9.81
    axes = np.transpose(kern.n_t, (2, 1, 0))
    tilt = np.degrees(np.arccos(np.clip(np.sum(axes * s.coil_axes[None], axis=2), -1, 1)))
    assert tilt.max() <= 3.0 + 1e-6 and tilt.max() > 2.5
    offset = np.abs(np.transpose(kern.c_t, (2, 1, 0)) - s.coil_centers_m[None])
    assert offset.max() <= 2e-3 + 1e-9
    cam = sim.camera._var
    assert cam is not None
    assert set(np.unique(cam["delay"])) == {0, 1, 2, 3}
    assert cam["noise_m"].max() <= 1e-3 and cam["drop"].max() <= 0.08 and cam["outlier"].max() <= 0.02
    # one in ten episodes lifts off: at rest on the floor, coils off, not ended by the floor contact
    lift = sim.lifting
    assert 0.07 < lift.mean() < 0.13
    np.testing.assert_allclose(phys.pos_m[lift, -1], s.workspace_lo_m[-1])
    assert np.all(phys.current_a[lift] == 0.0)
    _, _, term, _ = sim.step(np.zeros((2000, s.n_coils)))
    assert not term[lift].any() and term[~lift].mean() < 0.5


def test_camera_latency_drops_and_outliers_per_env():
    s = load_scenario("2d")
    cam = CameraModel(s, 3, seed=0, max_latency_frames=3)
    cam.set_variation(np.arange(3), noise_m=np.zeros(3), latency_frames=np.array([0, 2, 3]),
                      drop_prob=np.array([0.0, 0.0, 0.0]), outlier_prob=np.zeros(3))
    start = np.zeros((3, 2))
    cam.reset(None, start, 0.0)
    for k in range(1, 6):
        meas, _, new = cam.observe(np.full((3, 2), float(k)), k * 0.01)
        assert new.all()
        np.testing.assert_allclose(meas[:, 0], [k, max(k - 2, 0), max(k - 3, 0)])
    cam.set_variation(np.array([0]), noise_m=np.zeros(1), latency_frames=np.zeros(1, int), drop_prob=np.ones(1),
                      outlier_prob=np.zeros(1))
    t_before = cam.frame_t_s[0]
    meas, _, new = cam.observe(np.full((3, 2), 9.0), 0.06)
    assert not new[0] and meas[0, 0] == 5.0 and cam.frame_t_s[0] == t_before  # dropped: held, older
    cam.set_variation(np.array([1]), noise_m=np.zeros(1), latency_frames=np.zeros(1, int), drop_prob=np.zeros(1),
                      outlier_prob=np.ones(1))
    meas, _, _ = cam.observe(np.full((3, 2), 10.0), 0.07)
    s_lo, s_hi = s.workspace_lo_m, s.workspace_hi_m
    assert np.all((meas[1] >= s_lo) & (meas[1] <= s_hi))  # a false detection somewhere in the box
    with pytest.raises(ValueError, match="max_latency_frames"):
        cam.set_variation(np.array([2]), noise_m=np.zeros(1), latency_frames=np.array([4]), drop_prob=np.zeros(1),
                          outlier_prob=np.zeros(1))


def test_bad_domain_tables_are_refused():
    s = load_scenario("2d")
    with pytest.raises(UsageError, match="unknown key"):
        BatchSim(s, 4, domain={"k_rnage": 0.2})
    with pytest.raises(UsageError, match=r"domain.k_range = 2.0 is outside \[0.0, 0.9\]"):
        BatchSim(s, 4, domain={"k_range": 2.0})


def test_camera_corner_frac_puts_noise_and_latency_at_the_bench_ends():
    s = load_scenario("2d")
    base = {"noise_max_mm": 1.0, "latency_max_frames": 3, "drop_max": 0.05}
    plain = BatchSim(s, 4000, seed=3, domain=base)
    plain.reset()
    assert plain.camera._var is not None
    noise_plain = plain.camera._var["noise_m"]
    at_top_plain = np.isclose(noise_plain, 1e-3).mean()
    sim = BatchSim(s, 4000, seed=3, domain={**base, "camera_corner_frac": 0.6})
    sim.reset()
    cam = sim.camera._var
    assert cam is not None
    noise, delay = cam["noise_m"], cam["delay"]
    noise_lo = s.camera.noise_m  # the scenario's own noise is the low end
    assert noise.min() >= noise_lo - 1e-15 and noise.max() <= 1e-3 + 1e-15
    # about 30 % of the envs at the 1 mm end (0.6 x one half), none of the plain draws exactly there
    assert 0.25 < np.isclose(noise, 1e-3).mean() < 0.35 and at_top_plain == 0.0
    assert 0.25 < np.isclose(noise, noise_lo).mean() < 0.35
    # latency: uniform 0..3 (25 % at 3) plus the moved draws, 0.25 * 0.4 + 0.3 = 40 % at 3 frames
    assert 0.36 < (delay == 3).mean() < 0.44 and set(np.unique(delay)) == {0, 1, 2, 3}
    # noise and latency end independently: the 1 mm cells meet every latency
    assert set(np.unique(delay[np.isclose(noise, 1e-3)])) == {0, 1, 2, 3}
