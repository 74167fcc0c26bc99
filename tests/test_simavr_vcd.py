"""host/vcd.py on hand-written VCD text: time units, 1-bit and vector values, PWM measurement,
and the errors for a wire without whole periods and for a missing file."""

from __future__ import annotations

import pytest

from pentabot.errors import UsageError
from pentabot.firmware.vcd import measure_pwm, parse_vcd

HEADER = """$timescale 10 ns $end
$scope module logic $end
$var wire 1 ! pwm0 $end
$var wire 1 " flat $end
$var wire 8 # bus $end
$upscope $end
$enddefinitions $end
$dumpvars
x!
0"
b0 #
$end
"""


def pwm_vcd(tmp_path, period: int, high: int, n: int, start: int = 1000):
    lines = [HEADER, f"#{start - 1}", "0!"]
    for k in range(n):
        t = start + k * period
        lines += [f"#{t}", "1!", f"#{t + high}", "0!"]
    lines += [f"#{start + n * period}", "b10100101 #"]
    path = tmp_path / "t.vcd"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_pwm_frequency_and_duty(tmp_path):
    # 10 ns units: a 1 ms period is 100000 units; 1234 ticks of 0.5 us high = 61700 units.
    trace = parse_vcd(pwm_vcd(tmp_path, period=100_000, high=61_700, n=50))
    assert trace.timescale_s == pytest.approx(1e-8)
    m = measure_pwm(trace, "pwm0", 0.0, 1.0)
    assert m.periods == 49
    assert m.frequency_hz == pytest.approx(1000.0)
    assert m.high_s == pytest.approx(617e-6)
    assert m.duty == pytest.approx(0.617)


def test_window_limits_the_periods(tmp_path):
    trace = parse_vcd(pwm_vcd(tmp_path, period=100_000, high=25_000, n=50))
    m = measure_pwm(trace, "pwm0", 0.0100, 0.0205)  # rising edges at 10.01 ... 20.01 ms
    assert m.periods == 10 and m.duty == pytest.approx(0.25)


def test_values_and_vectors(tmp_path):
    trace = parse_vcd(pwm_vcd(tmp_path, period=1000, high=300, n=3))
    sig = trace["pwm0"]
    assert sig.value_at(0) == "x" and sig.value_at(1000) == "1" and sig.value_at(1300) == "0"
    assert trace["bus"].value_at(trace.end) == "10100101"
    assert sig.edges(True) == [1000, 2000, 3000]
    assert sig.edges(False, 1500) == [2300, 3300]


def test_a_flat_wire_has_no_pwm(tmp_path):
    trace = parse_vcd(pwm_vcd(tmp_path, period=1000, high=300, n=3))
    with pytest.raises(UsageError, match="fewer than two rising edges"):
        measure_pwm(trace, "flat", 0.0, 1.0)
    with pytest.raises(UsageError, match="not in the trace"):
        trace["nope"]


def test_missing_file(tmp_path):
    with pytest.raises(UsageError, match="cannot read VCD file"):
        parse_vcd(tmp_path / "missing.vcd")
