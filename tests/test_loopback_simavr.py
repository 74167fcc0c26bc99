"""Host link <-> the real AVR firmware in simavr: handshake, duties, telemetry, watchdog, refusal, resync.

Timing is not asserted here (simavr may run slower than real time on a loaded machine; the
simavr tests measure it in simulated time): only behaviour, with generous wall-clock timeouts.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from pentabot import protocol as proto
from pentabot.host.link import BoardLink
from pentabot.host.link_errors import CommandRefusedError, VersionMismatchError
from pentabot.firmware.simavr import SimavrProcess

pytestmark = pytest.mark.avr

FF = proto.FaultFlags
WALL_S = 10.0  # per answer; simavr can be several times slower than real time here


@pytest.fixture()
def sim(build_target):
    build_target("simavr")
    with SimavrProcess() as s:
        yield s


@pytest.fixture()
def link(sim):
    with BoardLink(sim.port, handshake_timeout_s=WALL_S, auto_reconnect=False) as lk:
        yield lk


def wait_fault(link: BoardLink, flag: int) -> proto.Telemetry:
    deadline = time.monotonic() + WALL_S
    while time.monotonic() < deadline:
        sample = link.wait_telemetry(WALL_S, request=True)
        if sample.faults & flag:
            return sample.msg
        time.sleep(0.02)
    raise AssertionError(f"fault {flag!r} never reported")


def test_handshake_with_the_avr_image(link):
    ident = link.identity
    assert (ident.protocol_major, ident.protocol_minor) == proto.PROTOCOL_VERSION
    assert ident.spec_hash == proto.SPEC_HASH
    assert ident.channels == 5 and ident.pwm_top == 2000 and ident.pwm_frequency_hz == 1000
    assert ident.reset_cause & proto.ResetCause.POWER_ON


def test_duties_and_telemetry_round_trip(link):
    link.configure(watchdog_timeout_ms=2000, timeout_s=WALL_S)  # a descheduled host must not trip it
    for d in ([0.5, -0.25, 0.0, 1.0, -1.0], [0.001, 0.0, -0.001, 0.3, 0.0]):
        sample = link.set_duties_and_wait(d, timeout_s=WALL_S)
        assert list(sample.msg.applied) == [int(np.rint(x * 2000)) for x in d]
        assert sample.faults == 0 and sample.msg.acked_seq == sample.seq
    assert link.wait_telemetry(WALL_S, request=True).msg.good_frames >= 4
    assert link.link_stats().rtt_count == 2


def test_watchdog_trip_and_recovery_on_the_avr(link):
    link.set_duties_and_wait([0.4, 0, 0, 0, 0], timeout_s=WALL_S)
    tele = wait_fault(link, FF.COMM_TIMEOUT)  # the host went quiet
    assert list(tele.applied) == [0] * 5
    with pytest.raises(CommandRefusedError, match="in_fault"):
        link.set_duties_and_wait([0.4, 0, 0, 0, 0], timeout_s=WALL_S)
    assert link.clear_fault(timeout_s=WALL_S).faults == 0
    assert list(link.set_duties_and_wait([0.4, 0, 0, 0, 0], timeout_s=WALL_S).msg.applied) == [800, 0, 0, 0, 0]


def test_configure_and_emergency_stop_on_the_avr(link):
    ack = link.configure(watchdog_timeout_ms=500, duty_limit=0.25, timeout_s=WALL_S)
    assert (ack.watchdog_timeout_ms, ack.duty_limit) == (500, 500)
    sample = link.set_duties_and_wait([1.0, -1.0, 0, 0, 0], timeout_s=WALL_S)
    assert list(sample.msg.applied) == [500, -500, 0, 0, 0] and sample.clamped_channels == [0, 1]
    assert link.emergency_stop(timeout_s=WALL_S).faults & FF.EMERGENCY_STOP
    tele = link.wait_telemetry(WALL_S, request=True).msg
    assert list(tele.applied) == [0] * 5


def test_avr_firmware_from_another_spec_is_refused(sim):
    with pytest.raises(VersionMismatchError, match="spec content differs"):
        BoardLink(sim.port, handshake_timeout_s=WALL_S, host_spec_hash=proto.SPEC_HASH ^ 0xFF).connect()


def test_avr_resyncs_after_garbage(link):
    rng = np.random.default_rng(11)
    link.configure(watchdog_timeout_ms=2000, timeout_s=WALL_S)
    for i in range(5):
        link.write_raw(rng.integers(1, 256, size=30, dtype=np.uint8).tobytes() + b"\x00")
        sample = link.set_duties_and_wait([0.1 * (i + 1), 0, 0, 0, 0], timeout_s=WALL_S)
        assert sample.msg.applied[0] == int(np.rint(0.1 * (i + 1) * 2000))
    tele = link.wait_telemetry(WALL_S, request=True).msg
    assert tele.crc_errors + tele.framing_errors >= 5
