"""Scenario files: the SPEC §3 geometry of the built-ins, and bad files refused with a
ConfigError that names the key."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from pentabot.errors import ConfigError
from pentabot.model.scenario import SCENARIO_DIR, load_scenario


def test_builtin_2d_geometry_matches_spec():
    s = load_scenario("2d")
    assert s.dim == 2 and s.n_coils == 2
    assert np.linalg.norm(s.coil_centers_m[0] - s.coil_centers_m[1]) == pytest.approx(0.15)
    down = np.array([0.0, -1.0])
    for c, n in zip(s.coil_centers_m, s.coil_axes, strict=True):
        assert np.degrees(np.arccos(n @ down)) == pytest.approx(45.0, abs=1e-5)
        assert np.sign(n[0]) == -np.sign(c[0])  # inward
    assert s.polarity.tolist() == [1, -1]
    np.testing.assert_allclose(s.workspace_size_m, [0.06, 0.04])
    np.testing.assert_allclose(s.workspace_center_m, [0.0, -0.075])
    assert s.ball_radius_m == pytest.approx((3 * 0.0008 / 7500 / (4 * np.pi)) ** (1 / 3))


def test_builtin_3d_geometry_matches_spec():
    s = load_scenario("3d")
    assert s.dim == 3 and s.n_coils == 5
    np.testing.assert_allclose(s.coil_axes[0], [0, 0, -1])
    for c, n in zip(s.coil_centers_m[1:], s.coil_axes[1:], strict=True):
        assert np.linalg.norm(c[:2]) == pytest.approx(0.06)
        assert np.degrees(np.arcsin(-n[2])) == pytest.approx(60.0, abs=1e-5)  # below horizontal
        assert n[:2] @ c[:2] < 0  # inward
    assert s.polarity[0] == -s.polarity[1:].mean() and len(set(s.polarity[1:])) == 1
    np.testing.assert_allclose(s.workspace_size_m, [0.035] * 3)


def test_transport_has_payload_and_path():
    s = load_scenario("transport")
    assert s.payload_mass_kg == pytest.approx(0.001)
    assert s.total_mass_kg > s.ball_mass_kg
    assert s.episode.target_mode == "path" and len(s.episode.path_waypoints_m) >= 2
    ys = [w[1] for w in s.episode.path_waypoints_m]
    assert min(ys) < s.workspace_center_m[1] < max(ys)  # lower region -> upper region


def _write(tmp_path, text):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return str(p)


BASE = (SCENARIO_DIR / "2d.toml").read_text()


@pytest.mark.parametrize(
    "edit, key",
    [
        (lambda t: t.replace("[ball]", "[ball]\ncolour = 3"), "ball.colour"),  # unknown key
        (lambda t: t.replace('name = "2d"', ""), "name"),  # missing key
        (lambda t: t.replace("supply_v = 60.0", 'supply_v = "60 V"'), "driver.supply_v"),  # wrong type
        (lambda t: t.replace("mass_kg = 0.0008", "mass_kg = 0.8e3"), "ball.mass_kg"),  # grams as kg
        (lambda t: t.replace("coil_l_h = 0.05", "coil_l_h = 50.0"), "driver.coil_l_h"),  # mH as H
        (lambda t: t.replace("substep_s = 0.001", "substep_s = 0.003"), "timing.substep_s"),  # > 1 ms
        (lambda t: t.replace("center_m = [0.0, -0.075]", "center_m = [0.0, -0.075, 0.0]"), "workspace.center_m"),
        (lambda t: t.replace("center_m = [0.0, -0.075]", "center_m = [-0.06, -0.02]"), "workspace"),  # into keep-out
        (
            lambda t: t.replace("center_m = [0.0, -0.075]", "center_m = [0.0, -0.3]"),
            "workspace.center_m",
        ),  # unreachable
        (lambda t: t.replace("current_limit_a = 2.0", "current_limit_a = 5.0"), "driver.current_limit_a"),
        (lambda t: t.replace("polarity = -1", "polarity = 0"), "coils[1].polarity"),
        (lambda t: t.replace("axis = [0.70710678, -0.70710678]", "axis = [0.0, 0.0]"), "axis"),
    ],
)
def test_bad_scenario_names_the_key(tmp_path, edit, key):
    text = edit(BASE)
    assert text != BASE
    with pytest.raises(ConfigError, match=re.escape(key)):
        load_scenario(_write(tmp_path, text))


def test_unknown_scenario_name_lists_builtins():
    with pytest.raises(ConfigError, match="2d, 3d, transport"):
        load_scenario("4d")


def test_with_overrides_rechecks_and_changes_copy():
    s = load_scenario("2d")
    t = s.with_overrides(coil_r_ohm=25.0, camera__noise_m=1e-3, fluid="air")
    assert t.coil_r_ohm == 25.0 and t.camera.noise_m == 1e-3 and t.fluid.medium == "air"
    assert s.coil_r_ohm == 30.0 and s.fluid.medium == "oil"
    assert t.effective_mass_kg < s.effective_mass_kg  # no added oil mass
    with pytest.raises(ConfigError, match="not reachable"):
        s.with_overrides(current_limit_a=0.2)
    with pytest.raises(ConfigError, match="unknown"):
        s.with_overrides(colour="red")


def test_a_scenario_file_with_a_base_states_only_what_differs(tmp_path):
    from pentabot.errors import ConfigError
    from pentabot.model.scenario import load_scenario

    f = tmp_path / "band.toml"
    f.write_text('base = "2d"\nname = "2d"\n[reward]\nband_bonus = 0.5\n')
    s, nominal = load_scenario(f), load_scenario("2d")
    assert s.reward.band_bonus == 0.5 and s.reward.sigma_p == nominal.reward.sigma_p  # a table is updated, not replaced
    assert np.allclose(s.coil_centers_m, nominal.coil_centers_m) and s.ball_mass_kg == nominal.ball_mass_kg
    shipped = load_scenario(Path(__file__).resolve().parents[1] / "training" / "scenarios" / "2d_band.toml")
    assert shipped.name == "2d" and shipped.reward.band_bonus > 0
    f.write_text('base = "nowhere.toml"\n')
    with pytest.raises(ConfigError, match="'base' = 'nowhere.toml' not found"):
        load_scenario(f)


def test_same_timing_is_a_file_s_rounding_and_never_an_unknown():
    from pentabot.model.scenario import same_timing

    assert same_timing(0.01, 0.010000000001) and same_timing(1000.0, 1000.0)
    assert not same_timing(0.01, 0.001) and not same_timing(0.01, 0.0101)
    assert not same_timing(float("nan"), 0.01) and not same_timing(float("nan"), float("nan"))


def test_a_rig_at_another_period_gets_a_camera_frame_per_period_and_keeps_its_latency_in_frames():
    from pentabot.model.scenario import at_period

    scn = load_scenario("2d")
    fast = at_period(scn, 0.001)
    assert fast.control_period_s == 0.001 and fast.camera.fps == 1000.0
    assert fast.camera.latency_frames == scn.camera.latency_frames
    # a given rate and latency in ms: the latency in frames is their product
    slow = at_period(scn, 0.01, fps=200.0, latency_ms=15.0)
    assert slow.camera.fps == 200.0 and slow.camera.latency_frames == 3
    assert scn.camera.fps == 100.0   # the original is unchanged
