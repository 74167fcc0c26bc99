"""The host's BoardLink against the real AVR firmware in simavr (loopback, issue 2 item 8):
handshake, every message, watchdog trip and recovery, refusal of a mismatched spec, and resync
after injected garbage."""

from __future__ import annotations

import time

import pytest

from pentabot import protocol as proto
from pentabot.host.link import BoardLink, duties_to_counts
from pentabot.host.link_errors import CommandRefusedError, VersionMismatchError
from pentabot.firmware.simavr import SimavrProcess

pytestmark = pytest.mark.avr

# simavr may run several times slower than real time here; the link's timeouts are wall time.
ANSWER_S = 5.0


@pytest.fixture(scope="module")
def board(build_target, tmp_path_factory):
    build_target("simavr")
    out = tmp_path_factory.mktemp("simavr_link")
    with SimavrProcess(log_path=out / "harness.log") as sim:
        yield sim


@pytest.fixture
def link(board):
    lk = BoardLink(board.port, handshake_timeout_s=20.0, auto_reconnect=False)
    lk.connect()
    yield lk
    lk.close()


def wait_until(pred, what: str, timeout_s: float = 30.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}")


def recover(link: BoardLink) -> None:
    """Leave the board without faults, for the next test."""
    if link.faults:
        link.clear_fault(ANSWER_S)


def test_handshake_reports_this_spec(link):
    assert link.identity.spec_hash == proto.SPEC_HASH
    assert (link.identity.protocol_major, link.identity.protocol_minor) == proto.PROTOCOL_VERSION
    assert link.identify(ANSWER_S).channels == 5


def test_every_message(link):
    recover(link)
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
    assert stop.faults & proto.FaultFlags.EMERGENCY_STOP
    with pytest.raises(CommandRefusedError):
        link.set_duties_and_wait([0.1, 0, 0, 0, 0], ANSWER_S)  # NAK in_fault
    assert link.clear_fault(ANSWER_S).faults == 0
    link.configure(watchdog_timeout_ms=100, telemetry_period_ms=20, duty_limit=1.0, timeout_s=ANSWER_S)


def test_watchdog_trip_and_recovery(link):
    recover(link)
    sample = link.set_duties_and_wait([0.3, 0, 0, 0, 0], ANSWER_S)
    assert sample.msg.applied[0] > 0
    # The host goes quiet: the board's watchdog turns the coils off and latches the fault.
    tripped = wait_until(
        lambda: (t := link.latest_telemetry()) and t.msg.faults & proto.FaultFlags.COMM_TIMEOUT and t, "comm_timeout"
    )
    assert tripped.coils_off
    assert link.clear_fault(ANSWER_S).faults == 0
    again = link.set_duties_and_wait([0.3, 0, 0, 0, 0], ANSWER_S)
    assert again.faults == 0 and again.msg.applied[0] > 0
    assert link.stop(ANSWER_S)


def test_mismatched_spec_is_refused(board):
    other = BoardLink(board.port, handshake_timeout_s=20.0, auto_reconnect=False, host_spec_hash=proto.SPEC_HASH ^ 0x1)
    with pytest.raises(VersionMismatchError) as info:
        other.connect()
    other.close()
    assert f"{proto.SPEC_HASH:08x}".lower() in str(info.value).lower()


def test_resync_after_garbage(link):
    recover(link)
    before = link.wait_telemetry(ANSWER_S, request=True).msg
    link.write_raw(bytes([0x13, 0x37, 0xFF, 0x00, 0x05, 0x01, 0x99, 0x98, 0x97, 0x00]) + b"\xaa" * 80 + b"\x00")
    assert link.identify(ANSWER_S).spec_hash == proto.SPEC_HASH  # the next valid frame gets through
    after = link.wait_telemetry(ANSWER_S, request=True).msg
    assert after.crc_errors + after.framing_errors > before.crc_errors + before.framing_errors
