"""Host <-> firmware emulator over a pty: handshake, every message, watchdog, refusal, resync, reconnect."""

from __future__ import annotations

import time

import numpy as np
import pytest

from pentabot import protocol as proto
from pentabot.firmware.emulator import EmulatorProcess
from pentabot.host.link import BoardLink
from pentabot.host.link_errors import (
    BoardFaultError,
    CommandRefusedError,
    LinkLostError,
    NoAnswerError,
    PortBusyError,
    VersionMismatchError,
)

FF = proto.FaultFlags


@pytest.fixture()
def emu(build_target):
    build_target("native")
    with EmulatorProcess() as e:
        yield e


@pytest.fixture()
def link(emu):
    with BoardLink(emu.port, auto_reconnect=False) as lk:
        yield lk


def wait_until(pred, timeout_s: float = 2.0, step_s: float = 0.01) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(step_s)
    return bool(pred())


def relaxed_watchdog(link: BoardLink, timeout_ms: int = 1000) -> None:
    """Lengthen the watchdog for tests that send sequences (retried: frames may be corrupted)."""
    for _ in range(10):
        try:
            link.configure(watchdog_timeout_ms=timeout_ms, timeout_s=0.3)
            return
        except NoAnswerError:
            continue
    raise AssertionError("configure never got through")


def applied_counts(emu: EmulatorProcess) -> list[int]:
    return emu.applied_counts()[1].tolist()


def test_handshake_reports_the_spec_this_host_was_built_from(emu):
    with BoardLink(emu.port) as link:
        ident = link.identity
        assert ident is not None  # set by the handshake
        assert (ident.protocol_major, ident.protocol_minor) == proto.PROTOCOL_VERSION
        assert ident.spec_hash == proto.SPEC_HASH
        assert ident.channels == proto.CHANNELS and ident.pwm_top == proto.PWM_TOP
        assert ident.pwm_frequency_hz == proto.PWM_FREQUENCY_HZ
        assert ident.watchdog_timeout_ms == proto.DEFAULT_WATCHDOG_TIMEOUT_MS
        assert ident.reset_cause & proto.ResetCause.POWER_ON
        assert link.identify() == ident  # asking again gives the same answer


def test_set_duties_reach_the_coils_and_come_back_in_the_duties_ack(emu, link):
    sample = link.set_duties_and_wait([0.5, -0.25, 1.0, -1.0, 0.001])
    want = [1000, -500, 2000, -2000, 2]
    assert list(sample.msg.applied) == want
    assert applied_counts(emu) == want  # what the emulated H-bridges drive
    assert sample.faults == 0
    assert np.allclose(sample.applied_duty, np.array(want) / proto.PWM_TOP)
    stats = link.link_stats()
    assert stats.rtt_count >= 1 and stats.rtt_p50_ms > 0
    assert stats.frames_sent >= 2 and stats.frames_received >= 2


def test_request_telemetry_answers_without_feeding_the_watchdog(emu, link):
    link.set_duties_and_wait([0.3, 0, 0, 0, 0])
    t0 = time.monotonic()
    while time.monotonic() - t0 < 0.25:  # requests only: the watchdog must still trip
        link.wait_telemetry(0.5, request=True)
        time.sleep(0.02)
    assert link.wait_telemetry(0.5, request=True).faults & FF.COMM_TIMEOUT
    assert applied_counts(emu) == [0] * 5


def test_configure_changes_limit_period_and_watchdog(emu, link):
    ack = link.configure(watchdog_timeout_ms=1000, telemetry_period_ms=0, duty_limit=0.5)
    assert (ack.watchdog_timeout_ms, ack.telemetry_period_ms, ack.duty_limit) == (1000, 0, 1000)
    assert link.identity.duty_limit == 1000
    sample = link.set_duties_and_wait([0.9, -0.9, 0.2, 0, 0])
    assert list(sample.msg.applied) == [1000, -1000, 400, 0, 0]  # clamped by the board
    assert sample.msg.clamped_mask == 0b11 and sample.clamped_channels == [0, 1]
    n = link.link_stats().frames_received
    time.sleep(0.15)  # period 0: the board says nothing on its own (and 150 ms < the watchdog)
    assert link.link_stats().frames_received == n
    assert link.wait_telemetry(0.5, request=True).faults == 0
    with pytest.raises(ValueError, match="watchdog_timeout_ms"):
        link.configure(watchdog_timeout_ms=5)  # refused by the host before it is sent


def test_board_refuses_a_bad_configure_with_a_nak(link):
    # a hand-made frame, as from a host that skipped the range check: nothing may change
    link.write_raw(proto.encode(proto.Configure(watchdog_timeout_ms=5000, telemetry_period_ms=20, duty_limit=100), 200))
    assert wait_until(lambda: link.last_nak is not None)
    assert link.last_nak.code == proto.NakCode.BAD_VALUE and link.last_nak.refers_seq == 200
    assert link.identify().watchdog_timeout_ms == proto.DEFAULT_WATCHDOG_TIMEOUT_MS
    assert link.link_stats().naks_by_code == {"bad_value": 1}


def test_unknown_message_is_naked_and_counted(link):
    raw = bytes((0x7E, 9)) + b"\x01\x02"
    frame = proto.cobs_encode(raw + proto.crc16(raw).to_bytes(2, "little")) + b"\x00"
    link.write_raw(frame)
    assert wait_until(lambda: link.last_nak is not None)
    assert link.last_nak.code == proto.NakCode.UNKNOWN_MESSAGE and link.last_nak.refers_id == 0x7E
    assert link.wait_telemetry(0.5, request=True).msg.unknown_messages == 1


def test_emergency_stop_latches_and_clear_fault_recovers(emu, link):
    link.set_duties_and_wait([0.4, 0.4, 0, 0, 0])
    ack = link.emergency_stop()
    assert ack.faults & FF.EMERGENCY_STOP
    assert applied_counts(emu) == [0] * 5
    with pytest.raises(CommandRefusedError, match="in_fault"):
        link.set_duties_and_wait([0.4, 0.4, 0, 0, 0])
    assert applied_counts(emu) == [0] * 5  # the refused command applied nothing
    with pytest.raises(BoardFaultError, match="emergency_stop"):
        link.check_fault()
    assert link.clear_fault().faults == 0
    assert list(link.set_duties_and_wait([0.4, 0.4, 0, 0, 0]).msg.applied) == [800, 800, 0, 0, 0]


def test_watchdog_trip_and_recovery(emu, link):
    """Stop feeding -> comm_timeout latched and coils off in the watchdog time -> clear -> drives again."""
    for i in range(10):  # every command differs, so the duty log dates the last one
        link.set_duties([0.1 + 0.01 * i, 0, 0, 0, 0])
        time.sleep(0.01)
    assert wait_until(lambda: applied_counts(emu) == [0] * 5, timeout_s=1.0)
    sample = link.wait_telemetry(0.5, request=True)
    assert sample.faults == FF.COMM_TIMEOUT and sample.coils_off
    t, duty = emu.duty_history()
    on = np.flatnonzero(np.any(duty != 0, axis=1))
    off_after = np.flatnonzero((np.arange(len(t)) > on[-1]) & np.all(duty == 0, axis=1))
    gap_ms = (t[off_after[0]] - t[on[-1]]) * 1e3
    # never early; the upper bound is loose because this is wall-clock time on a shared machine
    # (simavr's tests check timeout..timeout+2 ms in simulated time)
    assert 100.0 <= gap_ms <= 250.0, gap_ms
    with pytest.raises(CommandRefusedError):
        link.set_duties_and_wait([0.2, 0, 0, 0, 0])
    link.clear_fault()
    assert list(link.set_duties_and_wait([0.2, 0, 0, 0, 0]).msg.applied) == [400, 0, 0, 0, 0]
    assert applied_counts(emu) == [400, 0, 0, 0, 0]


def test_stalled_board_loop_trips_and_switches_coils_off(emu, link):
    link.configure(watchdog_timeout_ms=50)
    link.set_duties_and_wait([0.5, 0, 0, 0, 0])
    emu.stall(200)
    time.sleep(0.3)
    sample = link.wait_telemetry(1.0, request=True)
    assert sample.faults & (FF.LOOP_OVERRUN | FF.COMM_TIMEOUT)
    assert sample.coils_off and applied_counts(emu) == [0] * 5


def test_mismatched_spec_hash_is_refused_naming_both(emu):
    other = proto.SPEC_HASH ^ 0x1
    link = BoardLink(emu.port, host_spec_hash=other)
    with pytest.raises(VersionMismatchError) as info:
        link.connect()
    msg = str(info.value)
    assert f"0x{proto.SPEC_HASH:08x}" in msg and f"0x{other:08x}" in msg
    assert "spec content differs" in msg
    assert not link.connected
    with pytest.raises(LinkLostError):
        link.set_duties([0.5])  # never drives a board it refused
    assert applied_counts(emu) == [0] * 5


def test_other_major_version_is_refused(emu):
    with pytest.raises(VersionMismatchError, match=r"firmware speaks protocol 2\.0 .* host speaks 3\.0"):
        BoardLink(emu.port, host_version=(3, 0)).connect()


def test_resync_after_garbage_between_frames(emu, link):
    """Random bytes, then a delimiter: the board drops them (counted) and takes the next frame."""
    rng = np.random.default_rng(7)
    relaxed_watchdog(link)
    before = link.wait_telemetry(0.5, request=True).msg
    for i in range(20):
        link.write_raw(rng.integers(0, 256, size=int(rng.integers(1, 90)), dtype=np.uint8).tobytes() + b"\x00")
        sample = link.set_duties_and_wait([0.01 * (i + 1), 0, 0, 0, 0], timeout_s=0.5)
        assert sample.msg.applied[0] == round(0.01 * (i + 1) * proto.PWM_TOP)
    after = link.wait_telemetry(0.5, request=True).msg
    dropped_before = before.crc_errors + before.framing_errors + before.unknown_messages
    assert after.crc_errors + after.framing_errors + after.unknown_messages >= dropped_before + 20


def test_garbage_glued_to_a_frame_costs_only_that_frame(emu, link):
    """Garbage with no trailing 0x00 swallows the next frame; the one after it is accepted."""
    link.write_raw(b"\x13\x37\xca\xfe")  # no delimiter: merges with the next frame
    with pytest.raises(NoAnswerError):
        link.set_duties_and_wait([0.3, 0, 0, 0, 0], timeout_s=0.2)
    assert applied_counts(emu) == [0] * 5
    assert list(link.set_duties_and_wait([0.3, 0, 0, 0, 0]).msg.applied) == [600, 0, 0, 0, 0]


def test_corrupted_bytes_never_apply_a_wrong_duty(build_target):
    build_target("native")
    commanded = {round(0.001 * k * proto.PWM_TOP) for k in range(1, 400)}
    with (
        EmulatorProcess(corrupt_rate=0.02, seed=3) as emu,
        BoardLink(emu.port, auto_reconnect=False, handshake_timeout_s=5) as link,
    ):
        relaxed_watchdog(link)  # a descheduled test thread must not trip it mid-sequence
        for k in range(1, 400):
            link.set_duties([0.001 * k, 0, 0, 0, 0])
            time.sleep(0.002)
        tele = link.wait_telemetry(1.0, request=True).msg
        _, duty = emu.duty_history()  # every change of applied duty, none missed
    seen = {int(round(c)) for c in duty[:, 0] * proto.PWM_TOP} - {0}
    assert seen <= commanded  # every applied value was one the host sent
    assert len(seen) > 150  # about 27% of 16-byte frames carry a corrupted byte at this rate
    assert tele.crc_errors + tele.framing_errors > 0
    assert not np.any(duty[:, 1:])  # no corruption ever drove another channel


@pytest.mark.parametrize("auto", [True, False], ids=["background", "on-demand"])
def test_reconnects_after_the_emulator_is_killed_and_restarted(build_target, auto):
    """An unplug: the board goes away, a new one appears (maybe on another pty); the link comes back,
    either by itself (auto_reconnect) or when the caller asks (reconnect(), as the control loop does)."""
    build_target("native")
    current = {"emu": EmulatorProcess().start()}
    try:
        link = BoardLink(lambda: current["emu"].port, auto_reconnect=auto, reconnect_timeout_s=5.0,
                         backoff_initial_s=0.02)
        with link:
            link.set_duties_and_wait([0.5, 0, 0, 0, 0])
            current["emu"].stop()  # unplugged
            assert wait_until(lambda: link.state == ("down" if auto else "lost"), timeout_s=2.0)
            with pytest.raises(LinkLostError):
                link.set_duties([0.5, 0, 0, 0, 0])
            current["emu"] = EmulatorProcess().start()  # plugged back in (fresh boot)
            ident = link.reconnect(timeout_s=5.0)
            assert ident.spec_hash == proto.SPEC_HASH
            assert link.link_stats().reconnects == 1
            sample = link.set_duties_and_wait([0.25, 0, 0, 0, 0])
            assert list(sample.msg.applied) == [500, 0, 0, 0, 0]
            assert applied_counts(current["emu"]) == [500, 0, 0, 0, 0]
        assert applied_counts(current["emu"]) == [0] * 5  # leaving the block switched them off
    finally:
        current["emu"].stop()


def test_gives_up_reconnecting_after_the_timeout(build_target):
    build_target("native")
    emu = EmulatorProcess().start()
    port = emu.port
    link = BoardLink(port, reconnect_timeout_s=0.5, backoff_initial_s=0.02, handshake_timeout_s=0.2)
    try:
        link.connect()
        emu.stop()
        assert wait_until(lambda: link.state == "lost", timeout_s=3.0)
        with pytest.raises(LinkLostError, match="gave up reconnecting"):
            link.set_duties([0.1])
        with pytest.raises(LinkLostError):
            link.reconnect(timeout_s=0.3)
    finally:
        link.close()
        emu.stop()


def test_context_manager_leaves_coils_off_and_latches_on_error(emu):
    with BoardLink(emu.port) as link:
        link.set_duties_and_wait([0.7, -0.7, 0, 0, 0])
    assert applied_counts(emu) == [0] * 5  # immediately, not after the 100 ms watchdog
    with pytest.raises(RuntimeError), BoardLink(emu.port) as link:
        link.clear_fault()
        link.set_duties_and_wait([0.7, -0.7, 0, 0, 0])
        raise RuntimeError("controller crashed")
    assert applied_counts(emu) == [0] * 5
    assert emu.applied_counts()[2] & FF.EMERGENCY_STOP  # nothing re-applies duties until cleared


def test_link_at_115200_baud_pacing(build_target):
    build_target("native")
    with EmulatorProcess(baud=115200) as emu, BoardLink(emu.port, 115200) as link:
        relaxed_watchdog(link)
        for i in range(20):
            sample = link.set_duties_and_wait([0.05 * i, 0, 0, 0, -0.05 * i])
            assert sample.msg.applied[0] == round(0.05 * i * proto.PWM_TOP)
        stats = link.link_stats()
    # set_duties + duties_ack, 34 bytes at 10 bits per byte, cannot cross a 115200 baud line faster
    assert stats.rtt_p50_ms >= 34 * 10 / 115200 * 1e3


def test_a_second_host_on_the_same_port_is_refused(emu, link):
    """Two hosts feeding one board would fight over the coils: the port is opened exclusively."""
    with pytest.raises(PortBusyError, match="another pentabot"):
        BoardLink(emu.port, handshake_timeout_s=0.5).connect()
    assert link.set_duties_and_wait([0.1]).faults == 0  # the first host is undisturbed


def test_reconnects_on_a_stable_port_name(build_target, tmp_path):
    """Like a USB board that comes back as the same /dev/ttyACM0: `pentabot emulate --link PATH`."""
    import subprocess

    from pentabot.firmware.build import emulator_binary

    build_target("native")
    name = tmp_path / "ttyPENTABOT"

    def start() -> subprocess.Popen:
        proc = subprocess.Popen([str(emulator_binary()), "--link", str(name)], stdout=subprocess.PIPE,
                                stderr=subprocess.DEVNULL)
        assert proc.stdout is not None
        proc.stdout.readline()  # the pty path: the symlink exists from here on
        return proc

    proc = start()
    try:
        with BoardLink(str(name), reconnect_timeout_s=5.0, backoff_initial_s=0.02) as link:
            link.set_duties_and_wait([0.5])
            proc.terminate()
            proc.wait(5)
            assert wait_until(lambda: link.state == "down", timeout_s=2.0)
            proc = start()
            link.reconnect(timeout_s=5.0)
            assert list(link.set_duties_and_wait([0.5]).msg.applied) == [1000, 0, 0, 0, 0]
            assert link.link_stats().reconnects == 1
    finally:
        proc.terminate()
        proc.wait(5)
        if proc.stdout is not None:
            proc.stdout.close()


def test_a_replayed_set_duties_is_refused_and_counted(emu, link):
    """A frame with a seq the board already applied (a replay, another writer) changes nothing."""
    relaxed_watchdog(link)
    acks = []
    link.on_duties_ack(acks.append)
    sample = link.set_duties_and_wait([0.3, 0, 0, 0, 0])
    assert link.latest_duties_ack() is sample and acks[-1] is sample
    applied = link.latest_applied()  # the ack, or a periodic telemetry frame right after it
    assert applied is not None and list(applied.msg.applied) == [600, 0, 0, 0, 0]
    old = (sample.seq - 5) & 0xFF
    link.write_raw(proto.encode(proto.SetDuties(duties=(2000, 2000, 0, 0, 0)), old))
    assert wait_until(lambda: link.link_stats().naks_by_code.get("stale_seq", 0) == 1)
    assert link.last_nak.code == proto.NakCode.STALE_SEQ and link.last_nak.refers_seq == old
    tele = link.wait_telemetry(0.5, request=True)
    assert tele.msg.stale_commands == 1 and list(tele.msg.applied) == [600, 0, 0, 0, 0]
    assert link.set_duties_and_wait([0.1]).msg.applied[0] == 200  # the link's own sequence goes on
    stats = link.link_stats()
    assert stats.duties_acked == stats.duties_sent >= 2  # the raw replay is not the link's own
