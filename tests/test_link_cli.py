"""`pentabot board info|duty|watch|stop|clear` against the emulator: output, coils off, clear errors."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from pentabot import protocol as proto
from pentabot.cli import main
from pentabot.firmware.emulator import EmulatorProcess


@pytest.fixture()
def emu(build_target):
    build_target("native")
    with EmulatorProcess() as e:
        yield e


def board(*args: str) -> int:
    return main(["board", *args])


def test_info_prints_identity_and_counters(emu, capsys):
    assert board("info", "--port", emu.port) == 0
    out = capsys.readouterr().out
    assert f"protocol {proto.PROTOCOL_VERSION[0]}.{proto.PROTOCOL_VERSION[1]}" in out
    assert f"spec 0x{proto.SPEC_HASH:08x}" in out
    assert "reset cause: power_on" in out
    assert "PWM 1000 Hz" in out and "watchdog timeout 100 ms" in out
    assert "good frames" in out and "crc errors" in out and "framing errors" in out
    assert "faults: none" in out


def test_duty_holds_while_feeding_the_watchdog_then_zero(emu, capsys):
    assert board("duty", "--port", emu.port, "0.5", "-0.25", "0", "0", "1", "--hold", "0.4") == 0
    out = capsys.readouterr().out
    assert "counts [1000, -500, 0, 0, 2000]" in out
    assert "coils off: confirmed" in out
    t, duty = emu.duty_history()
    on = np.flatnonzero(duty[:, 0] != 0)
    held_s = t[on[-1] + 1] - t[on[0]]  # from switch-on to the zero command
    assert 0.35 <= held_s <= 1.0  # held past 0.1 s only because the watchdog was fed
    assert emu.applied_counts()[1].tolist() == [0] * 5


def test_duty_clears_the_comm_timeout_a_previous_session_left(emu, capsys):
    assert board("duty", "--port", emu.port, "0.1", "--hold", "0") == 0

    time.sleep(0.2)  # the host went quiet: the armed watchdog trips
    assert emu.applied_counts()[2] & proto.FaultFlags.COMM_TIMEOUT
    assert board("duty", "--port", emu.port, "0.2", "--hold", "0") == 0
    assert "cleared latched fault(s): comm_timeout" in capsys.readouterr().out


def test_stop_latches_and_duty_refuses_until_cleared(emu, capsys):
    assert board("stop", "--port", emu.port) == 0
    assert "emergency stop" in capsys.readouterr().out
    assert board("duty", "--port", emu.port, "0.5") == 4  # exit 4: the board is in fault
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "emergency_stop" in err and "Traceback" not in err
    assert emu.applied_counts()[1].tolist() == [0] * 5
    assert board("clear", "--port", emu.port) == 0
    assert "faults now none" in capsys.readouterr().out
    assert board("duty", "--port", emu.port, "0.5", "--hold", "0.05") == 0


def test_duty_with_clear_fault_drives_after_a_stop(emu, capsys):
    assert board("stop", "--port", emu.port) == 0
    assert board("duty", "--port", emu.port, "-0.5", "--hold", "0.05", "--clear-fault") == 0
    assert "counts [-1000, 0, 0, 0, 0]" in capsys.readouterr().out


def test_watch_prints_live_telemetry_lines(emu, capsys):
    assert board("watch", "--port", emu.port, "--count", "3", "--rate", "50") == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("t=")]
    assert len(lines) == 3
    assert all("faults=-" in ln and "duty[" in ln for ln in lines)
    assert emu.applied_counts()[2] == 0  # watching armed nothing, so nothing tripped


@pytest.mark.parametrize(
    "args, message, code",
    [
        (["duty", "--port", "{port}", "1.5"], "argument D: must be in [-1, 1]", 2),
        (["duty", "--port", "{port}", "0", "0", "0", "0", "0", "0"], "at most 5 duties", 2),
        (["duty", "--port", "{port}", "0.1", "--period-ms", "150"], "does not beat the board's watchdog", 2),
        (["info", "--port", "/dev/pentabot-no-such-port"], "no such serial port", 4),
        (["info"], "no port given", 2),
    ],
)
def test_bad_input_gives_a_clear_error_and_exit_2(emu, capsys, monkeypatch, args, message, code):
    monkeypatch.delenv("PENTABOT_PORT", raising=False)
    assert board(*[a.format(port=emu.port) for a in args]) == code  # 2 usage, 4 no board there
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert emu.applied_counts()[1].tolist() == [0] * 5


def test_silent_port_is_reported_by_the_cli(capsys):
    master, slave = os.openpty()
    try:
        assert board("info", "--port", os.ttyname(slave), "--timeout", "0.3") == 4  # exit 4: nothing answers there
        assert "no answer to identify" in capsys.readouterr().err
    finally:
        os.close(master)
        os.close(slave)
