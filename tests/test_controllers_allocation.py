"""Current allocation: the bounded least-squares solver is exact, and Gauss-Newton on the dipole
model finds currents that hold the ball across the workspace within the polarity bounds."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from pentabot.model import field
from pentabot.model.controllers import allocation
from pentabot.model.scenario import load_scenario


@pytest.fixture(scope="module", params=["2d", "3d"])
def scenario(request):
    return load_scenario(request.param)


def test_box_qp_matches_a_reference_bounded_least_squares(scenario):
    rng = np.random.default_rng(1)
    lower, upper = allocation.current_bounds(scenario)
    weight = scenario.net_weight_n
    for _ in range(50):
        pos = scenario.workspace_center_m + rng.uniform(-1, 1, scenario.dim) * scenario.workspace_half_m
        op = np.clip(rng.uniform(-2, 2, scenario.n_coils), lower, upper) + 0.01 * scenario.polarity
        jac = allocation.force_jacobian(pos, op, scenario) / weight
        want = rng.normal(size=scenario.dim) * 2.0  # often infeasible: bounds become active
        damping, reg = 0.05, 1e-3
        got = allocation._qp_step(jac, want, op, lower, upper, damping, reg)
        # The same problem as a stacked least squares for an independent solver.
        a = np.vstack([jac, np.sqrt(damping) * np.eye(op.size), np.sqrt(reg) * np.eye(op.size)])
        b = np.concatenate([want, np.sqrt(damping) * op, np.zeros(op.size)])
        ref = lsq_linear(a, b, bounds=(lower, upper), tol=1e-12).x
        np.testing.assert_allclose(got, ref, atol=1e-7)


def test_force_is_the_jacobian_times_the_currents(scenario):
    # The allocation relies on F(I) = J(I) I (degree-one homogeneity of the dipole force).
    rng = np.random.default_rng(2)
    for _ in range(10):
        pos = scenario.workspace_center_m + rng.uniform(-1, 1, scenario.dim) * scenario.workspace_half_m
        cur = rng.uniform(-2, 2, scenario.n_coils)
        f = field.magnetic_force(pos[None], cur[None], scenario)[0]
        np.testing.assert_allclose(allocation.force_jacobian(pos, cur, scenario) @ cur, f, rtol=1e-9, atol=1e-15)


def test_gauss_newton_holds_the_ball_across_the_workspace_within_the_bounds(scenario):
    lower, upper = allocation.current_bounds(scenario)
    weight = scenario.net_weight_n
    want = -allocation.static_load_n(scenario)
    rng = np.random.default_rng(3)
    points = scenario.workspace_center_m + rng.uniform(-0.8, 0.8, (25, scenario.dim)) * scenario.workspace_half_m
    for pos in points:
        cur, resid, _ = allocation.allocate_gauss_newton(
            pos, want, np.zeros(scenario.n_coils), scenario, lower, upper, weight, 0.3, 1e-4, 40, 1e-6 * weight,
            restart_tol_n=0.01 * weight,
        )
        assert resid < 0.01 * weight, f"no hold currents found at {pos}"
        assert np.all(cur >= lower - 1e-12) and np.all(cur <= upper + 1e-12)
        # Each coil on its preferred sign (or off): the ball never flips.
        assert np.all(cur * scenario.polarity >= -1e-12)
        net = field.net_static_force(pos[None], cur[None], scenario)[0]
        assert np.linalg.norm(net) < 0.01 * weight


def test_duty_is_current_times_resistance_over_supply():
    s = load_scenario("2d")
    duty = allocation.currents_to_duty(np.array([1.0, -0.5]), s)
    np.testing.assert_allclose(duty, [1.0 * 30.0 / 60.0, -0.5 * 30.0 / 60.0])
    assert np.all(np.abs(allocation.currents_to_duty(np.array([10.0, -10.0]), s)) <= s.max_duty)


def test_gauss_newton_with_one_field_evaluation_matches_fresh_jacobians(scenario, monkeypatch):
    # allocate_gauss_newton evaluates the fields at the ball once and reuses them for every
    # iterate and restart; with a fresh evaluation per Jacobian (the old path) the same currents.
    lower, upper = allocation.current_bounds(scenario)
    weight = scenario.net_weight_n
    rng = np.random.default_rng(5)
    points = scenario.workspace_center_m + rng.uniform(-0.8, 0.8, (6, scenario.dim)) * scenario.workspace_half_m
    want = -allocation.static_load_n(scenario) + rng.normal(0.0, 0.2 * weight, scenario.dim)

    def run():
        return [allocation.allocate_gauss_newton(pos, want, np.zeros(scenario.n_coils), scenario, lower, upper,
                                                 weight, 0.3, 1e-4, 6, 1e-6 * weight, restart_tol_n=0.01 * weight)
                for pos in points]

    reused = run()

    class Fresh:
        """A CoilFieldAt that evaluates the fields anew for every Jacobian."""

        def __init__(self, pos_m, scn):
            self.pos_m, self.scn = pos_m, scn

        def current_jacobian(self, cur):
            return field.force_current_jacobian(self.pos_m, np.atleast_2d(cur), self.scn)

    calls = []
    monkeypatch.setattr(allocation, "field_at",
                        lambda pos, scn: calls.append(1) or Fresh(np.asarray(pos, float)[None], scn))
    fresh = run()
    assert len(calls) == len(points)  # one field evaluation per solve
    for (c1, r1, s1), (c2, r2, s2) in zip(reused, fresh, strict=True):
        np.testing.assert_allclose(c1, c2, rtol=1e-10, atol=1e-12)
        assert s1 == s2 and abs(r1 - r2) <= 1e-9 * weight


@pytest.mark.parametrize("n", [1, 2, 3, 5])
def test_the_small_cholesky_solve_matches_numpy(n):
    rng = np.random.default_rng(n)
    for _ in range(20):
        a = rng.normal(size=(n + 2, n))
        h = a.T @ a + 0.05 * np.eye(n)        # as the allocation builds it: J'J + (damping + reg) I
        g = rng.normal(size=n)
        np.testing.assert_allclose(allocation.solve_spd(h, g), np.linalg.solve(h, g), rtol=1e-10, atol=1e-12)
    # not positive definite: numpy's general solve answers instead
    h = np.array([[1.0, 2.0], [2.0, 1.0]])
    np.testing.assert_allclose(allocation.solve_spd(h, np.array([1.0, 0.0])), np.linalg.solve(h, [1.0, 0.0]))
