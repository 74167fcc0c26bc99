"""Tests of the controllable-region analysis (`pentabot.sim.area`): the paper's two findings, a
known reachable point, that every reported equilibrium is one, and the methods agreeing."""

from __future__ import annotations

import numpy as np
import pytest

from pentabot.model import field
from pentabot.sim import area
from pentabot.model.scenario import load_scenario


@pytest.fixture(scope="module")
def sc2():
    return load_scenario("2d")


@pytest.fixture(scope="module")
def sc3():
    return load_scenario("3d")


@pytest.fixture(scope="module")
def quick_2d(sc2):
    # the buoyancy-reduced weight: at M g (the default) the 15 mm quick grid holds the same two
    # cells at 0.5 A for both layouts, too coarse to order them
    return area.analyse(sc2, None, quick=True, progress_bar=False, weight="net")


def test_opposite_polarity_gives_a_larger_area(quick_2d):
    by = {m.polarity_name: m for m in quick_2d.maps}
    for i in range(len(by["same"].limits_a)):
        assert by["opposite"].size(i) > by["same"].size(i) > 0


def test_larger_current_limit_gives_a_larger_area(quick_2d):
    for mp in quick_2d.maps:
        sizes = [mp.size(i) for i in range(len(mp.limits_a))]
        assert all(b > a for a, b in zip(sizes, sizes[1:], strict=False)), (mp.polarity_name, sizes)
    assert all(ok for _, ok, _ in quick_2d.findings())


def test_workspace_centre_is_reachable_with_2a_opposite_polarity(sc2):
    centre = sc2.workspace_center_m[None]
    need, cur = area.hold_currents_2d(centre, sc2, np.array([1.0, -1.0]))
    assert need[0] <= 2.0
    # the currents found hold the ball: gravity + buoyancy + magnetic force cancel
    resid = np.linalg.norm(field.net_static_force(centre, cur, sc2)) / sc2.net_weight_n
    assert resid < 1e-9
    assert cur[0, 0] > 0 > cur[0, 1]  # the polarity's signs


def test_same_polarity_cannot_hold_the_workspace_centre_with_2a(sc2):
    need, _ = area.hold_currents_2d(sc2.workspace_center_m[None], sc2, np.array([1.0, 1.0]))
    assert not need[0] <= 2.0


def test_every_reported_equilibrium_is_one(quick_2d, sc2):
    for mp in quick_2d.maps:
        ok = mp.reachable[-1]
        assert ok.sum() > 5
        f = field.net_static_force(mp.points_m[ok], mp.hold_current_a[ok], sc2)
        assert np.max(np.linalg.norm(f, axis=1)) / sc2.net_weight_n < 1e-8
        # within the limit and with the polarity's signs
        assert np.all(np.max(np.abs(mp.hold_current_a[ok]), axis=1) <= mp.limits_a[-1] * (1 + 1e-9))
        assert np.all(mp.hold_current_a[ok] * mp.polarity >= -1e-12)
        assert not np.any(mp.reachable[:, mp.excluded])  # keep-out excluded


def test_exact_2d_search_agrees_with_the_bounded_least_squares(sc2):
    axes, pts = area.grid(sc2.coil_centers_m.mean(axis=0), area.SCAN_EXTENT_M, 0.015)
    shape = tuple(len(a) for a in axes)
    for name, pol in area.polarity_sets(sc2).items():
        exact = area.scan_2d(pts, sc2, name, pol, [1.0], 0.015, n_angles=360)
        lsq = area.scan_lsq(pts, sc2, name, pol, [1.0], 0.015**2, shape=shape)
        # the least squares can only miss points, never invent them
        assert not np.any(lsq.reachable[0] & ~exact.reachable[0])
        missed = np.count_nonzero(exact.reachable[0] & ~lsq.reachable[0])
        assert missed <= max(2, 0.05 * exact.reachable[0].sum()), (name, missed)


def test_paper_current_grid_scan_agrees_with_the_exact_search(sc2):
    rng = np.random.default_rng(3)
    _, pts = area.grid(sc2.coil_centers_m.mean(axis=0), area.SCAN_EXTENT_M, 0.01)
    pol = np.array([1.0, -1.0])
    exact = area.scan_2d(pts, sc2, "opposite", pol, [2.0], 0.01, n_angles=360)
    inside = np.flatnonzero(exact.reachable[0])
    # where the holding current is well resolved by the current grid (near a coil a few mA hold
    # the ball and one grid step overshoots the weight many times: the grid method's blind spot)
    cur = exact.hold_current_a[inside]
    inside = inside[(np.min(np.abs(cur), axis=1) > 0.2) & (np.max(np.abs(cur), axis=1) < 1.8)]
    far = np.flatnonzero(~exact.reachable[0] & ~exact.excluded)
    # points well away (>= 2 cells) from any reachable one
    d = np.min(np.linalg.norm(pts[far][:, None] - pts[inside][None], axis=-1), axis=1)
    far = far[d > 0.025]
    a = area.grid_scan_residual(pts[rng.choice(inside, 12, replace=False)], sc2, pol, 2.0, 121)
    b = area.grid_scan_residual(pts[rng.choice(far, 12, replace=False)], sc2, pol, 2.0, 121)
    assert np.all(a < 0.05)  # a current grid of 17 mA steps lands within 5 % of the weight
    assert np.all(b > 0.05)


def test_3d_workspace_centre_reachable_and_quick_volume(sc3):
    pol = area.polarity_sets(sc3)["scenario"]
    cur, resid = area.solve_hold_currents(sc3.workspace_center_m[None], sc3, pol, 2.0)
    assert resid[0] < area.REACH_TOL
    assert np.linalg.norm(field.net_static_force(sc3.workspace_center_m[None], cur, sc3)) / sc3.net_weight_n < 1e-4
    assert np.all(cur * pol >= 0) and np.max(np.abs(cur)) <= 2.0
    axes, pts = area.grid(sc3.workspace_center_m, 0.06, 0.015)
    mp = area.scan_lsq(pts, sc3, "scenario", pol, [0.5, 2.0], 0.015**3, shape=tuple(len(a) for a in axes))
    assert mp.size(1) > mp.size(0) > 0
    assert np.all(mp.reachable[0] <= mp.reachable[1])  # nested limits


def test_grid_contains_its_centre_and_rejects_bad_steps():
    axes, pts = area.grid([0.0, -0.075], 0.3, 0.005)
    assert len(axes[0]) == 61 and np.any(np.all(np.isclose(pts, [0.0, -0.075]), axis=1))
    from pentabot.errors import UsageError

    with pytest.raises(UsageError):
        area.grid([0.0, 0.0], 0.3, 0.0)


def test_transport_path_is_holdable_in_oil_but_not_at_m_g_and_a_dropped_payload_cannot_lift_off():
    from pentabot.model.scenario import load_scenario
    from pentabot.sim.area import path_feasibility, weighted

    tr = load_scenario("transport")
    net = path_feasibility(tr)
    assert net.all_feasible and 1.6 < net.need_a.max() < net.limit_a  # 1.8 g net of buoyancy: ~1.8 A of 2 A
    assert net.floor_need_a > net.limit_a  # the floor below it needs more than 2 A
    assert tr.workspace_lo_m[-1] < net.lowest_held_m < min(w[-1] for w in tr.episode.path_waypoints_m)
    paper = path_feasibility(weighted(tr, "paper"))  # M g, no buoyancy: the lower legs are out of reach
    assert not paper.all_feasible and paper.need_a.max() > paper.limit_a
