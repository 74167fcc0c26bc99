"""The dipole field model: analytic force and Jacobians against finite differences, the hold
current against the closed-form on-axis value, and Earnshaw's open-loop instability."""

from __future__ import annotations

import numpy as np
import pytest

from pentabot.model import field
from pentabot.model.scenario import load_scenario
from pentabot.model.targets import random_targets


@pytest.fixture(scope="module", params=["2d", "3d"])
def scen(request):
    return load_scenario(request.param)


def _points_and_currents(scen, n=20, seed=0):
    rng = np.random.default_rng(seed)
    pos = random_targets(scen, rng, n, margin=1.0)
    cur = rng.uniform(-scen.current_limit_a, scen.current_limit_a, size=(n, scen.n_coils))
    return pos, cur


def test_force_matches_finite_difference_of_energy(scen):
    pos, cur = _points_and_currents(scen)
    force = field.magnetic_force(pos, cur, scen)
    h = 1e-6
    fd = np.zeros_like(force)
    for j in range(scen.dim):
        e = np.zeros(scen.dim)
        e[j] = h
        fd[:, j] = -(field.potential_energy(pos + e, cur, scen) - field.potential_energy(pos - e, cur, scen)) / (2 * h)
    rel = np.linalg.norm(force - fd, axis=1) / np.linalg.norm(fd, axis=1)
    assert rel.max() < 1e-5


def test_field_jacobian_matches_finite_difference(scen):
    pos, _ = _points_and_currents(scen, n=5)
    jac = field.field_jacobian_per_amp(pos, scen.coil_centers_m, scen.coil_axes)
    h = 1e-7
    for j in range(scen.dim):
        e = np.zeros(scen.dim)
        e[j] = h
        fd = (field.field_per_amp(pos + e, scen.coil_centers_m, scen.coil_axes)
              - field.field_per_amp(pos - e, scen.coil_centers_m, scen.coil_axes)) / (2 * h)
        np.testing.assert_allclose(jac[..., j], fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max())


def test_force_current_jacobian_matches_finite_difference(scen):
    pos, cur = _points_and_currents(scen, n=5)
    jac = field.force_current_jacobian(pos, cur, scen)
    h = 1e-6
    for i in range(scen.n_coils):
        e = np.zeros(scen.n_coils)
        e[i] = h
        fd = (field.magnetic_force(pos, cur + e, scen) - field.magnetic_force(pos, cur - e, scen)) / (2 * h)
        np.testing.assert_allclose(jac[:, :, i], fd, rtol=1e-5, atol=1e-7 * np.abs(fd).max())


@pytest.mark.parametrize("model", ["dipole", "finite"])
def test_one_ball_jacobian_from_a_reused_field_equals_the_batched_path(scen, model):
    # The controllers evaluate the coils' fields at the ball once per period (CoilFieldAt) and take
    # every Gauss-Newton linearization from it: each must equal the batched force_current_jacobian
    # row for that ball and those currents, to rounding.
    s = scen.with_overrides(field_model__model=model)
    pos, cur = _points_and_currents(s, n=8, seed=4)
    batched = field.force_current_jacobian(pos, cur, s)
    for k in range(pos.shape[0]):
        at = field.CoilFieldAt(pos[k], s)
        for trial in (cur[k], 0.5 * cur[k] + 0.1, cur[(k + 1) % pos.shape[0]]):
            np.testing.assert_allclose(at.current_jacobian(trial)[0],
                                       field.force_current_jacobian(pos[k:k + 1], trial[None], s)[0],
                                       rtol=1e-12, atol=1e-12 * np.abs(batched).max())
        np.testing.assert_allclose(at.current_jacobian(cur[k])[0], batched[k], rtol=1e-12,
                                   atol=1e-12 * np.abs(batched).max())
        # and F(I) = J(I) I is the force kernel's force (the model exists once)
        np.testing.assert_allclose(at.current_jacobian(cur[k])[0] @ cur[k],
                                   field.magnetic_force(pos[k:k + 1], cur[k:k + 1], s)[0],
                                   rtol=1e-9, atol=1e-12 * np.abs(batched).max())


def test_hold_current_below_one_coil_matches_closed_form():
    # SPEC §2: "about 0.3 A holds the 0.8 g ball 75 mm below a coil on its axis" (in air).
    # On the axis |B| = 2 I / r^3, so F = 6 k I / r^4 = M g.
    s = load_scenario("3d").with_overrides(fluid="air")
    r = 0.075
    pos = np.array([[0.0, 0.0, -r]])
    one = s.with_overrides(coil_centers_m=s.coil_centers_m[:1], coil_axes=s.coil_axes[:1], polarity=s.polarity[:1])
    cur, resid = field.hold_currents(pos, one)
    expected = one.net_weight_n * r**4 / (6 * one.k)
    assert resid[0] < 1e-9
    assert cur[0, 0] == pytest.approx(expected, rel=1e-6)
    assert 0.25 < expected < 0.35


def test_workspace_is_reachable_with_2a_and_hold_cancels_gravity(scen):
    pts = random_targets(scen, np.random.default_rng(1), 30, margin=1.0)
    cur, resid = field.hold_currents(pts, scen)
    assert np.abs(cur).max() <= scen.current_limit_a + 1e-12
    assert resid.max() < 1e-6
    np.testing.assert_allclose(field.net_static_force(pts, cur, scen), 0.0, atol=1e-8)


def test_every_equilibrium_is_unstable_in_open_loop(scen):
    # Earnshaw: |B| is subharmonic, so trace(stiffness) = k Laplacian|B| >= 0 and some
    # eigenvalue is positive: a displaced ball is pushed further away.
    pts = random_targets(scen, np.random.default_rng(2), 15, margin=1.0)
    cur, _ = field.hold_currents(pts, scen)
    stiff = field.stiffness_batch(pts, cur, scen)
    eig = np.linalg.eigvalsh(stiff)
    assert (eig.max(axis=1) > 0).all()
    assert (np.trace(stiff, axis1=1, axis2=2) > -1e-9).all()


def test_hold_table_interpolates_within_one_percent(scen):
    table = field.hold_current_table(scen)
    pts = random_targets(scen, np.random.default_rng(3), 50, margin=0.6)
    resid = np.linalg.norm(field.net_static_force(pts, table.lookup(pts), scen), axis=1) / scen.net_weight_n
    assert resid.max() < 0.01
