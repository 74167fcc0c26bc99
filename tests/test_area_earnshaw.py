"""Earnshaw check of the controllable-region analysis: every equilibrium found is unstable in
open loop (a positive eigenvalue of dF/dr), and the stiffness has the trace the theorem demands."""

from __future__ import annotations

import numpy as np
import pytest

from pentabot.model import field
from pentabot.sim import area
from pentabot.model.scenario import load_scenario


@pytest.fixture(scope="module")
def sc2():
    return load_scenario("2d")


def _equilibria_2d(sc2, polarity):
    _, pts = area.grid(sc2.coil_centers_m.mean(axis=0), area.SCAN_EXTENT_M, 0.015)
    mp = area.scan_2d(pts, sc2, "x", polarity, [2.0], 0.015, n_angles=360)
    ok = mp.reachable[0]
    return mp.points_m[ok], mp.hold_current_a[ok]


@pytest.mark.parametrize("polarity", [[1.0, -1.0], [1.0, 1.0]])
def test_all_2d_equilibria_are_unstable(sc2, polarity):
    pts, cur = _equilibria_2d(sc2, np.array(polarity))
    rep = area.earnshaw(pts, cur, sc2)
    assert rep.n == len(pts) > 5
    assert rep.unstable_fraction == 1.0
    assert rep.unstable_fraction_3d == 1.0
    assert rep.max_eigenvalue_n_m > 0 and rep.median_growth_rate_1_s > 0
    # drag slows the runaway but cannot stop it
    assert 0 < rep.median_growth_rate_drag_1_s < rep.median_growth_rate_1_s


def test_stiffness_trace_is_non_negative_in_3d_embedding(sc2):
    """Earnshaw in its exact form: div F = k lap|B| >= 0, so trace(dF/dr) >= 0 in 3D."""
    pts, cur = _equilibria_2d(sc2, np.array([1.0, -1.0]))
    sc3 = area.embed_2d_in_3d(sc2)
    k3 = field.stiffness_batch(np.insert(pts, 1, 0.0, axis=1), cur, sc3)
    tr = np.trace(k3, axis1=1, axis2=2)
    scale = np.max(np.abs(k3), axis=(1, 2))
    assert np.all(tr > -1e-6 * scale)
    # the embedding reproduces the 2D rig in the plane y = 0
    k2 = field.stiffness_batch(pts, cur, sc2)
    assert np.allclose(k3[:, [0, 2]][:, :, [0, 2]], k2, rtol=1e-5, atol=1e-9 * scale.max())


def test_3d_equilibria_are_unstable():
    sc3 = load_scenario("3d")
    pol = area.polarity_sets(sc3)["scenario"]
    _, pts = area.grid(sc3.workspace_center_m, 0.04, 0.01)
    cur, resid = area.solve_hold_currents(pts, sc3, pol, 2.0)
    ok = resid < area.REACH_TOL
    assert ok.sum() > 20
    rep = area.earnshaw(pts[ok], cur[ok], sc3)
    assert rep.unstable_fraction == 1.0
    k = field.stiffness_batch(pts[ok], cur[ok], sc3)
    assert np.all(np.trace(k, axis1=1, axis2=2) > -1e-6 * np.max(np.abs(k), axis=(1, 2)))
