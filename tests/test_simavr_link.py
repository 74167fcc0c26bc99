"""The host's BoardLink against the real AVR firmware in simavr: handshake, duties and telemetry,
every message, watchdog trip and recovery, refusal of a mismatched spec, resync after garbage.

One simavr board for the module (each test leaves it without faults and with the default
configuration). Timing is not asserted here (simavr may run several times slower than real
time on a loaded machine; the simavr tests measure it in simulated time): only behaviour, with
generous wall-clock timeouts.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from pentabot import protocol as proto
from pentabot.firmware.simavr import SimavrProcess
from pentabot.host.link import BoardLink, duties_to_counts
from pentabot.host.link_errors import CommandRefusedError, VersionMismatchError

pytestmark = pytest.mark.avr

FF = proto.FaultFlags
ANSWER_S = 10.0  # per answer; simavr can be several times slower than real time here


@pytest.fixture(scope="module")
def board(build_target, tmp_path_factory):
    build_target("simavr")
    out = tmp_path_factory.mktemp("simavr_link")
    with SimavrProcess(log_path=out / "harness.log") as sim:
        yield sim


@pytest.fixture
def link(board):
    with BoardLink(board.port, handshake_timeout_s=20.0, auto_reconnect=False) as lk:
        recover(lk)
        yield lk
        recover(lk)


def recover(link: BoardLink) -> None:
    """Leave the board without faults, its watchdog disarmed (clear_fault disarms it: a
    previous test's last set_duties must not trip it in the next test; simavr now runs at
    real time, so that trip comes within the default timeout), and with the configuration
    it boots with."""
    link.clear_fault(ANSWER_S)
    link.configure(watchdog_timeout_ms=proto.DEFAULT_WATCHDOG_TIMEOUT_MS,
                   telemetry_period_ms=proto.DEFAULT_TELEMETRY_PERIOD_MS, duty_limit=1.0, timeout_s=ANSWER_S)


def wait_until(pred, what: str, timeout_s: float = 30.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}")


def test_handshake_reports_this_spec(link):
    ident = link.identity
    assert (ident.protocol_major, ident.protocol_minor) == proto.PROTOCOL_VERSION
    assert ident.spec_hash == proto.SPEC_HASH
    assert ident.channels == 5 and ident.pwm_top == 2000 and ident.pwm_frequency_hz == 1000
    assert ident.reset_cause & proto.ResetCause.POWER_ON
    assert link.identify(ANSWER_S).channels == 5


def test_duties_and_telemetry_round_trip(link):
    link.configure(watchdog_timeout_ms=2000, timeout_s=ANSWER_S)  # a descheduled host must not trip it
    for d in ([0.5, -0.25, 0.0, 1.0, -1.0], [0.001, 0.0, -0.001, 0.3, 0.0]):
        sample = link.set_duties_and_wait(d, timeout_s=ANSWER_S)
        assert list(sample.msg.applied) == [int(np.rint(x * 2000)) for x in d]
        assert sample.faults == 0 and sample.msg.acked_seq == sample.seq
    assert link.wait_telemetry(ANSWER_S, request=True).msg.good_frames >= 4
    assert link.link_stats().rtt_count == 2


def test_every_message(link):
    ack = link.configure(watchdog_timeout_ms=500, telemetry_period_ms=50, duty_limit=0.5, timeout_s=ANSWER_S)
    assert (ack.watchdog_timeout_ms, ack.telemetry_period_ms, ack.duty_limit) == (500, 50, round(0.5 * proto.PWM_TOP))
    sample = link.set_duties_and_wait([0.25, -0.75, 0.0, 0.0, 1.0], ANSWER_S)
    want, _ = duties_to_counts([0.25, -0.75, 0.0, 0.0, 1.0], 5, proto.PWM_TOP)
    limit = ack.duty_limit
    assert sample.msg.applied == tuple(max(-limit, min(limit, c)) for c in want)  # clamped to the limit
    assert bin(sample.msg.clamped_mask).count("1") >= 2
    seq = link.request_telemetry()
    wait_until(lambda: (t := link.latest_telemetry()) and t.msg.last_seq == seq, "requested telemetry")
    stop = link.emergency_stop(ANSWER_S)
    assert stop.faults & FF.EMERGENCY_STOP
    assert list(link.wait_telemetry(ANSWER_S, request=True).msg.applied) == [0] * 5
    with pytest.raises(CommandRefusedError, match="in_fault"):
        link.set_duties_and_wait([0.1, 0, 0, 0, 0], ANSWER_S)
    assert link.clear_fault(ANSWER_S).faults == 0


def test_watchdog_trip_and_recovery(link):
    sample = link.set_duties_and_wait([0.4, 0, 0, 0, 0], ANSWER_S)
    assert sample.msg.applied[0] == 800
    # The host goes quiet: the board's watchdog turns the coils off and latches the fault.
    tripped = wait_until(
        lambda: (t := link.latest_telemetry()) and t.msg.faults & FF.COMM_TIMEOUT and t, "comm_timeout"
    )
    assert tripped.coils_off and list(tripped.msg.applied) == [0] * 5
    with pytest.raises(CommandRefusedError, match="in_fault"):
        link.set_duties_and_wait([0.4, 0, 0, 0, 0], ANSWER_S)
    assert link.clear_fault(ANSWER_S).faults == 0
    again = link.set_duties_and_wait([0.4, 0, 0, 0, 0], ANSWER_S)
    assert again.faults == 0 and list(again.msg.applied) == [800, 0, 0, 0, 0]
    assert link.stop(ANSWER_S)


def test_mismatched_spec_is_refused(board):
    other = BoardLink(board.port, handshake_timeout_s=20.0, auto_reconnect=False, host_spec_hash=proto.SPEC_HASH ^ 0xFF)
    with pytest.raises(VersionMismatchError, match="spec content differs") as info:
        other.connect()
    other.close()
    assert f"{proto.SPEC_HASH:08x}" in str(info.value).lower()


def test_resync_after_garbage(link):
    link.configure(watchdog_timeout_ms=2000, timeout_s=ANSWER_S)
    before = link.wait_telemetry(ANSWER_S, request=True).msg
    link.write_raw(bytes([0x13, 0x37, 0xFF, 0x00, 0x05, 0x01, 0x99, 0x98, 0x97, 0x00]) + b"\xaa" * 80 + b"\x00")
    assert link.identify(ANSWER_S).spec_hash == proto.SPEC_HASH  # the next valid frame gets through
    rng = np.random.default_rng(11)
    for i in range(5):
        link.write_raw(rng.integers(1, 256, size=30, dtype=np.uint8).tobytes() + b"\x00")
        sample = link.set_duties_and_wait([0.1 * (i + 1), 0, 0, 0, 0], timeout_s=ANSWER_S)
        assert sample.msg.applied[0] == int(np.rint(0.1 * (i + 1) * 2000))
    after = link.wait_telemetry(ANSWER_S, request=True).msg
    assert after.crc_errors + after.framing_errors >= before.crc_errors + before.framing_errors + 6
