"""Host link pieces that need no board: duty conversion, fault names, port and silence errors."""

from __future__ import annotations

import os
import threading
import time

import numpy as np
import pytest

from pentabot import protocol as proto
from pentabot.errors import PentabotError
from pentabot.host.link import BoardLink, duties_to_counts, fault_names, nak_name, reset_cause_names
from pentabot.host.link_errors import NoAnswerError, PortNotFoundError, VersionMismatchError
from pentabot.host.link_stats import LinkStats


def test_duties_map_to_pwm_counts_with_sign_and_padding():
    counts, clamped = duties_to_counts([1.0, -1.0, 0.5, -0.25], 5, 2000)
    assert counts == (2000, -2000, 1000, -500, 0)  # missing 5th channel is 0
    assert clamped == 0


def test_out_of_range_duties_are_clipped_and_counted():
    counts, clamped = duties_to_counts([1.5, -7.0, 0.0, 1.0, -1.0], 5, 2000)
    assert counts == (2000, -2000, 0, 2000, -2000)
    assert clamped == 2


@pytest.mark.parametrize("bad", [[float("nan")], [0.0, float("inf")], [], [0.0] * 6])
def test_non_finite_or_wrong_count_duties_are_refused(bad):
    with pytest.raises(ValueError):
        duties_to_counts(bad, 5, 2000)


def test_fault_and_reset_bits_decode_to_spec_names():
    flags = int(proto.FaultFlags.COMM_TIMEOUT | proto.FaultFlags.EMERGENCY_STOP) | 0x8000
    assert fault_names(flags) == ["comm_timeout", "emergency_stop", "bit15"]
    assert fault_names(0) == []
    assert reset_cause_names(int(proto.ResetCause.WATCHDOG)) == ["watchdog"]
    assert nak_name(int(proto.NakCode.IN_FAULT)) == "in_fault"
    assert nak_name(200) == "code200"


def test_fault_names_equal_the_flag_enum_for_every_value():
    """fault_names' tables (built once) name what iterating the spec's FaultFlags names."""
    known = 0
    for f in proto.FaultFlags:
        known |= f.value
    for flags in [*range(0x100), *(1 << b for b in range(8, 16)), 0xFFFF, 0x8001, 0x1234]:
        want = [str(f.name).lower() for f in proto.FaultFlags if flags & f.value]
        want += [f"bit{b}" for b in range(16) if flags & ~known & (1 << b)]
        assert fault_names(flags) == want


def test_the_readers_read_takes_what_came_and_wakes_on_cancel():
    """_read_available (the reader thread's read): every byte written, in order, however it is
    chunked; b"" on a timeout and on cancel_read(); a closed port raises as pyserial's read."""
    import serial

    from pentabot.host.link import _read_available

    master, slave = os.openpty()
    ser = serial.Serial(os.ttyname(slave), 115200, timeout=0.05)
    try:
        assert _read_available(ser, 0.01) == b""
        sent = bytes(range(256)) * 3
        os.write(master, sent[:100])
        os.write(master, sent[100:])
        got = b""
        deadline = time.monotonic() + 2.0
        while len(got) < len(sent) and time.monotonic() < deadline:
            got += _read_available(ser, 0.05)
        assert got == sent
        ser.cancel_read()
        t0 = time.monotonic()
        assert _read_available(ser, 1.0) == b""
        assert time.monotonic() - t0 < 0.5
        ser.close()
        with pytest.raises(serial.SerialException):
            _read_available(ser, 0.01)
    finally:
        ser.close()
        os.close(master)
        os.close(slave)


def test_the_merged_counters_equal_the_separate_ones():
    """add_sent / add_received / add_ack (one lock each, per frame) count what add(),
    set_decoder_errors() and add_rtt() count."""
    a, b = LinkStats(), LinkStats()
    a.add_sent(12, True)
    a.add_sent(7, False)
    a.add_received(40, 2, 1, 3, 0)
    a.add_ack(0.002)
    a.add_ack(None)
    b.add(frames_sent=1, bytes_sent=12, duties_sent=1)
    b.add(frames_sent=1, bytes_sent=7, duties_sent=0)
    b.add(bytes_received=40, frames_received=2)
    b.set_decoder_errors(1, 3, 0)
    b.add(duties_acked=1)
    b.add_rtt(0.002)
    b.add(duties_acked=1)
    assert a.snapshot() == b.snapshot()
    assert a.rtt_samples_s().tolist() == b.rtt_samples_s().tolist() == [0.002]


def test_version_mismatch_message_names_both_versions_and_hashes():
    err = VersionMismatchError((1, 2), 0x12345678, (1, 3), 0xABCDEF01, "the minor versions differ")
    msg = str(err)
    assert "1.2" in msg and "1.3" in msg
    assert "0x12345678" in msg and "0xabcdef01" in msg
    assert "pentabot flash" in msg
    assert isinstance(err, PentabotError)


def test_missing_port_lists_the_ports_found(tmp_path):
    link = BoardLink(str(tmp_path / "ttyNOPE"), handshake_timeout_s=0.5)
    with pytest.raises(PortNotFoundError) as info:
        link.connect()
    assert "ttyNOPE" in str(info.value)
    assert "serial ports found" in str(info.value)


def test_silent_port_raises_no_answer_within_the_timeout():
    master, slave = os.openpty()  # a "board" that never answers
    try:
        link = BoardLink(os.ttyname(slave), handshake_timeout_s=0.4)
        t0 = time.monotonic()
        with pytest.raises(NoAnswerError) as info:
            link.connect()
        assert time.monotonic() - t0 < 2.0
        msg = str(info.value)
        assert "identify" in msg and "baud" in msg and "not one byte came back" in msg
        assert not link.connected
        # the host did ask: identify frames reached the port
        assert proto.encode(proto.Identify(), 0) in b"\x00" + os.read(master, 4096)
    finally:
        os.close(master)
        os.close(slave)


def test_garbage_only_port_is_reported_as_a_likely_baud_problem():
    """Bytes that never form a valid frame (what a wrong baud rate looks like) are named as such."""
    master, slave = os.openpty()
    stop = threading.Event()

    def babble() -> None:  # a board at another baud rate: bytes, but no valid frame
        while not stop.is_set():
            os.write(master, bytes(range(1, 60)) + b"\x00\x55\x55\x00")
            time.sleep(0.02)

    t = threading.Thread(target=babble, daemon=True)
    try:
        t.start()
        link = BoardLink(os.ttyname(slave), handshake_timeout_s=0.4)
        with pytest.raises(NoAnswerError) as info:
            link.connect()
        assert "wrong baud rate" in str(info.value)
        assert link.link_stats().framing_errors + link.link_stats().crc_errors > 0
    finally:
        stop.set()
        t.join()
        os.close(master)
        os.close(slave)


def test_stats_percentiles_and_counters():
    stats = LinkStats()
    for ms in range(1, 101):
        stats.add_rtt(ms / 1e3)
    stats.add(frames_sent=3)
    stats.add_nak("in_fault")
    snap = stats.snapshot()
    assert snap.frames_sent == 3 and snap.naks == 1 and snap.naks_by_code == {"in_fault": 1}
    assert snap.rtt_count == 100
    assert snap.rtt_p50_ms == pytest.approx(50.5)
    assert snap.rtt_p99_ms == pytest.approx(99.01)
    assert any("p99" in line for line in snap.lines())
    assert np.allclose(stats.rtt_samples_s()[:2], [0.001, 0.002])
