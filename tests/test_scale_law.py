"""Tests of the scaling-law calculator: the paper's two predictions, the 2/7 law, the CLI."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pentabot.cli import main
from pentabot.errors import UsageError
from pentabot.sim import scaling


@pytest.mark.parametrize(
    "name, size_m, mass_kg, size_sig, mass_sig",
    [("lifting-magnet", 1.1, 26.2, 2, 3), ("tokamak", 27.3, 3.8e5, 3, 2)],
)
def test_presets_reproduce_the_papers_predictions(name, size_m, mass_kg, size_sig, mass_sig):
    ref, coil = scaling.preset(name)
    pred = scaling.predict(ref, coil.moment_a_m2)
    assert scaling.round_sig(pred.size_m, size_sig) == size_m
    assert scaling.round_sig(pred.mass_kg, mass_sig) == mass_kg
    assert pred.volume_m3 == pytest.approx(pred.size_m**3)


def test_preset_coils_carry_the_papers_coil_data():
    _, lift = scaling.preset("lifting-magnet")
    _, tok = scaling.preset("tokamak")
    assert lift.current_a == 154.0 and lift.area_m2 == pytest.approx(math.pi * 1.2**2)
    assert tok.current_a == 75e3 and tok.area_m2 == pytest.approx(10.5**2)


def test_paper_check_finds_no_common_reference_moment_with_equal_turns():
    chk = scaling.paper_check()
    assert all(c.reproduces for c in chk.values())
    # the size ratios behind the paper's masses: 32 and 780 times the 3.5 cm cube
    assert chk["lifting-magnet"].size_ratio_from_mass == pytest.approx(32.0, rel=2e-3)
    assert chk["tokamak"].size_ratio_from_mass == pytest.approx(780.0, rel=2e-3)
    mm = scaling.turn_rule_mismatch()
    assert mm["required_turns_ratio"] == pytest.approx(6.0, rel=0.02)
    assert abs(math.log(mm["equal_turns"])) > math.log(5)
    assert abs(math.log(mm["turns_in_proportion_to_height"])) > math.log(5)


@settings(max_examples=60, deadline=None)
@given(
    m0=st.floats(1e-4, 1e3),
    factor=st.floats(1.01, 1e8),
    size=st.floats(1e-3, 1.0),
    mass=st.floats(1e-5, 1.0),
)
def test_size_scales_exactly_with_the_two_sevenths_power(m0, factor, size, mass):
    ref = scaling.ReferenceRig(size_m=size, mass_kg=mass, moment_a_m2=m0)
    pred = scaling.predict(ref, m0 * factor)
    assert pred.size_m / size == pytest.approx(factor ** (2.0 / 7.0), rel=1e-12)
    assert pred.mass_kg / mass == pytest.approx(factor ** (6.0 / 7.0), rel=1e-12)
    # inverse law returns the moment ratio
    assert scaling.implied_moment_ratio(size, pred.size_m) == pytest.approx(factor, rel=1e-9)


def test_doubling_the_moment_grows_the_size_by_two_to_the_two_sevenths():
    ref = scaling.ReferenceRig(0.035, 0.8e-3, 1.0)
    a = scaling.predict(ref, 10.0)
    b = scaling.predict(ref, 20.0)
    assert b.size_m / a.size_m == pytest.approx(2 ** (2 / 7), rel=1e-12)


def test_aligned_object_uses_the_quarter_power():
    ref = scaling.ReferenceRig(0.035, 0.8e-3, 1.0)
    pred = scaling.predict(ref, 16.0, scaling.EXPONENTS["aligned"])
    assert pred.size_ratio == pytest.approx(2.0)


def test_bad_input_is_a_usage_error():
    ref = scaling.ReferenceRig(0.035, 0.8e-3, 1.0)
    with pytest.raises(UsageError):
        scaling.predict(ref, -1.0)
    with pytest.raises(UsageError):
        scaling.predict(scaling.ReferenceRig(0.035, 0.8e-3, float("nan")), 1.0)
    with pytest.raises(UsageError):
        scaling.preset("stellarator")


def test_cli_preset_prints_pass(capsys):
    assert main(["scale", "--preset", "tokamak"]) == 0
    out = capsys.readouterr().out
    assert "27.3 m" in out and "PASS" in out


def test_cli_custom_coil_without_reference_moment_is_a_clear_error(capsys):
    assert main(["scale", "--current", "154", "--diameter", "2.4"]) == 2
    assert "--ref-moment" in capsys.readouterr().err


def test_cli_custom_coil(capsys):
    assert main(["scale", "--moment", "128", "--ref-moment", "1", "--ref-size", "0.01"]) == 0
    out = capsys.readouterr().out
    # 128^(2/7) = 2^2 = 4 -> 4 cm
    assert "4 cm" in out
