"""Ball dynamics: energy conservation of the integrator, R-L coil currents, drag and added
mass, walls, open-loop instability, and one code path for 1 and N envs."""

from __future__ import annotations

import numpy as np
import pytest

from pentabot.model import field
from pentabot.sim.physics import BallPhysics
from pentabot.model.scenario import load_scenario


def _frictionless(name):
    return load_scenario(name).with_overrides(walls=False, fluid__viscosity_pa_s=0.0, fluid__drag_coeff=0.0,
                                              substep_s=1e-4)


def test_energy_is_conserved_in_a_bounded_oscillation():
    # 3D: at the centre's outer-coil hold (the four outer coils carry it; not the minimum-power
    # hold, the central coil alone) the vertical direction is stable (negative stiffness
    # eigenvalue) and, by the rig's symmetry, motion along the axis stays on it.
    s = _frictionless("3d")
    centre = s.workspace_center_m
    cur, _ = field.hold_currents(centre[None], s, starts=[s.polarity * 0.5], use_polarity=False, descend=False)
    assert np.abs(cur[0, 0]) < 0.01 * np.abs(cur[0, 1])
    eig, vec = np.linalg.eigh(field.stiffness(centre, cur[0], s))
    assert eig[0] < 0
    ph = BallPhysics(s, 1)
    ph.reset(pos_m=(centre + 0.003 * vec[:, 0])[None], current_a=cur)
    e0 = ph.energy_j()[0]
    energies, kinetic, offsets = [], [], []
    for _ in range(60):  # 0.6 s, more than half a period
        ph.step(None, 0.01)
        energies.append(ph.energy_j()[0])
        kinetic.append(0.5 * s.effective_mass_kg * np.sum(ph.vel_m_s[0] ** 2))
        offsets.append(np.linalg.norm(ph.pos_m[0] - centre))
    exchanged = max(kinetic)
    assert exchanged > 1e-9  # it really oscillates
    assert max(offsets) < 0.005  # bounded
    assert np.max(np.abs(np.array(energies) - e0)) < 0.01 * exchanged


def test_energy_is_conserved_while_falling_away_from_an_unstable_point():
    s = _frictionless("2d")
    centre = s.workspace_center_m
    cur, _ = field.hold_currents(centre[None], s)
    ph = BallPhysics(s, 1)
    ph.reset(pos_m=(centre + [0.0005, 0.0003])[None], current_a=cur)
    e0 = ph.energy_j()[0]
    drift = []
    for _ in range(15):
        ph.step(None, 0.01)
        drift.append(abs(ph.energy_j()[0] - e0))
    kinetic = 0.5 * s.effective_mass_kg * np.sum(ph.vel_m_s[0] ** 2)
    assert np.linalg.norm(ph.pos_m[0] - centre) > 0.002  # Earnshaw: it runs away
    assert max(drift) < 0.01 * kinetic


def test_open_loop_hold_diverges_from_small_offset():
    s = load_scenario("2d").with_overrides(walls=False)
    centre = s.workspace_center_m
    cur, _ = field.hold_currents(centre[None], s)
    duty = cur / s.max_current_a
    ph = BallPhysics(s, 1)
    ph.reset(pos_m=(centre + [1e-4, 0.0])[None], current_a=cur)
    for _ in range(100):
        ph.step(duty)
    assert np.linalg.norm(ph.pos_m[0] - centre) > 10 * 1e-4


def test_coil_current_follows_rl_dynamics():
    s = load_scenario("2d")
    ph = BallPhysics(s, 2)
    ph.reset(pos_m=np.tile(s.workspace_center_m, (2, 1)))
    tau = s.coil_l_h / s.coil_r_ohm
    ph.step(np.array([[0.5, -0.25], [1.0, 0.0]]), duration_s=tau)
    steady = np.array([[0.5, -0.25], [1.0, 0.0]]) * s.supply_v / s.coil_r_ohm
    np.testing.assert_allclose(ph.current_a, steady * (1 - np.exp(-1)), rtol=1e-9)
    ph.step(np.array([[0.5, -0.25], [1.0, 0.0]]), duration_s=30 * tau)
    np.testing.assert_allclose(ph.current_a, steady, rtol=1e-9)
    ph.step(np.array([[7.0, -7.0], [1.0, 0.0]]), duration_s=30 * tau)  # duty clipped to [-1, 1]
    np.testing.assert_allclose(ph.current_a[0], [s.current_limit_a, -s.current_limit_a], rtol=1e-9)


def test_initial_acceleration_and_terminal_velocity_in_oil():
    s = load_scenario("2d").with_overrides(walls=False, workspace_size_m=[0.06, 0.04])
    ph = BallPhysics(s, 1)
    ph.reset(pos_m=s.workspace_center_m[None])
    ph.step(np.zeros((1, 2)), duration_s=s.substep_s)
    # buoyancy lowers the pull, added mass (1/2 rho V) slows the response
    assert ph.vel_m_s[0, 1] / s.substep_s == pytest.approx(-s.net_weight_n / s.effective_mass_kg, rel=1e-9)
    ph.step(np.zeros((1, 2)), duration_s=4.0)
    v = -ph.vel_m_s[0, 1]
    # steady fall: linear + quadratic drag = net weight
    drag = s.linear_drag_n_s_m * v + s.quadratic_drag_n_s2_m2 * v * v
    assert drag == pytest.approx(s.net_weight_n, rel=1e-3)


def test_ball_stops_on_the_floor_inelastically():
    s = load_scenario("2d")
    ph = BallPhysics(s, 1)
    ph.reset(pos_m=s.workspace_center_m[None], vel_m_s=np.array([[0.05, 0.0]]))
    contact = False
    for _ in range(100):
        contact |= bool(ph.step(np.zeros((1, 2)))[0])
    assert contact
    assert ph.pos_m[0, 1] == pytest.approx(s.workspace_lo_m[1])
    assert ph.vel_m_s[0, 1] == 0.0
    assert s.workspace_lo_m[0] <= ph.pos_m[0, 0] <= s.workspace_hi_m[0]


@pytest.mark.parametrize("name", ["2d", "3d"])
def test_batch_of_n_equals_n_single_runs(name):
    s = load_scenario(name)
    rng = np.random.default_rng(4)
    n = 5
    pos = s.workspace_center_m + rng.uniform(-1, 1, (n, s.dim)) * s.workspace_half_m * 0.5
    duties = rng.uniform(-0.5, 0.5, (20, n, s.n_coils))
    batch = BallPhysics(s, n)
    batch.reset(pos_m=pos)
    for d in duties:
        batch.step(d)
    for i in range(n):
        one = BallPhysics(s, 1)
        one.reset(pos_m=pos[i:i + 1])
        for d in duties:
            one.step(d[i:i + 1])
        np.testing.assert_allclose(one.pos_m[0], batch.pos_m[i], rtol=0, atol=1e-12)
        np.testing.assert_allclose(one.vel_m_s[0], batch.vel_m_s[i], rtol=0, atol=1e-12)


def test_keepout_without_walls_stops_the_ball_outside_the_coil():
    s = load_scenario("2d").with_overrides(walls=False)
    ph = BallPhysics(s, 1)
    start = s.coil_centers_m[0] + s.coil_axes[0] * 0.03
    ph.reset(pos_m=start[None])
    touched = False
    for _ in range(50):
        touched |= bool(ph.step(np.array([[1.0, 0.0]]))[0])  # full pull towards coil 0
    assert touched
    dist = np.linalg.norm(ph.pos_m[0] - s.coil_centers_m[0])
    assert dist >= s.keepout_radius_m + s.ball_radius_m - 1e-3
    assert np.isfinite(ph.pos_m).all()
