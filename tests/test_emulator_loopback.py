"""The firmware emulator over its pseudo-terminal: handshake, duties, watchdog, stalls, fault
injection, pacing, the duty side channel and the `pentabot emulate` command."""

from __future__ import annotations

import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from typing import TypeVar

import numpy as np
import pytest
import serial

from pentabot import protocol as p
from pentabot.firmware import emulator as emu_mod
from pentabot.firmware.emulator import EmulatorError, EmulatorOptions, EmulatorProcess

M = TypeVar("M", bound=p.Message)


@pytest.fixture(scope="module", autouse=True)
def _built(build_target):
    build_target("native")


class Board:
    """A minimal raw client: pyserial + the protocol codec (the real host link is tested elsewhere)."""

    def __init__(self, port: str, baud: int = 115200) -> None:
        self.ser = serial.Serial(port, baud, timeout=0.01)
        self.dec = p.FrameDecoder()
        self.seq = 0
        self.inbox: list[tuple[int, p.Message]] = []

    def send(self, msg: p.Message) -> int:
        self.seq = (self.seq + 1) & 0xFF
        self.ser.write(p.encode(msg, self.seq))
        return self.seq

    def pump(self) -> None:
        self.inbox += self.dec.feed(self.ser.read(max(1, self.ser.in_waiting)))

    def wait_for(self, cls: type[M], timeout_s: float = 1.0, pred: Callable[[M], object] = lambda m: True) -> M:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for i, (_, m) in enumerate(self.inbox):
                if isinstance(m, cls) and pred(m):
                    del self.inbox[: i + 1]
                    return m
            self.pump()
        raise AssertionError(f"no {cls.__name__} within {timeout_s} s; got {[type(m).__name__ for _, m in self.inbox]}")

    def close(self) -> None:
        self.ser.close()

    def __enter__(self) -> Board:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def test_pwm_top_of_the_side_channel_matches_the_spec():
    assert emu_mod.PWM_TOP == p.PWM_TOP


def test_identify_and_set_duties_over_the_pty():
    with EmulatorProcess() as emu, Board(emu.port) as b:
        b.send(p.Configure(watchdog_timeout_ms=2000, telemetry_period_ms=20, duty_limit=2000))
        assert b.wait_for(p.ConfigureAck).watchdog_timeout_ms == 2000  # a loaded PC may pause us
        b.send(p.Identify())
        reply = b.wait_for(p.IdentifyReply)
        assert (reply.protocol_major, reply.protocol_minor) == p.PROTOCOL_VERSION
        assert reply.spec_hash == p.SPEC_HASH
        assert reply.channels == 5 and reply.pwm_top == 2000 and reply.pwm_frequency_hz == 1000
        assert reply.reset_cause == p.ResetCause.POWER_ON
        assert reply.watchdog_timeout_ms == 2000
        seq = b.send(p.SetDuties(duties=(2000, -1000, 0, 500, -1)))
        t = b.wait_for(p.DutiesAck, pred=lambda m: m.acked_seq == seq)
        assert t.applied == (2000, -1000, 0, 500, -1) and t.clamped_mask == 0
        t_s, duty = emu.applied_duties()
        assert t_s > 0
        assert abs(emu.epoch_monotonic_s() + t_s - time.monotonic()) < 0.5  # one clock for sim and host
        np.testing.assert_allclose(duty, [1.0, -0.5, 0.0, 0.25, -1 / 2000])
        times, hist = emu.duty_history()
        assert hist.shape[1] == 5 and times.shape[0] == hist.shape[0]
        np.testing.assert_allclose(hist[-1], duty)


def test_watchdog_turns_coils_off_on_time_and_latches():
    with EmulatorProcess() as emu, Board(emu.port) as b:
        b.send(p.SetDuties(duties=(800, 800, 0, 0, 0)))
        b.wait_for(p.DutiesAck, pred=lambda m: m.applied[0] == 800)
        time.sleep(0.3)
        _, counts, faults = emu.applied_counts()
        assert not counts.any()
        # A loaded PC can preempt the emulator for a whole timeout: it then reports that
        # pass as a loop overrun, which trips first (the right call for a real board too).
        assert faults & (p.FaultFlags.COMM_TIMEOUT | p.FaultFlags.LOOP_OVERRUN)
        times, hist = emu.duty_history()
        on = times[np.flatnonzero(hist[:, 0] > 0)[0]]
        off = times[np.flatnonzero((hist[:, 0] == 0) & (times > on))[0]]
        if faults == p.FaultFlags.COMM_TIMEOUT:
            assert 0.100 <= off - on < 0.100 + 0.050  # timeout, plus scheduling slack
        seq = b.send(p.SetDuties(duties=(800, 0, 0, 0, 0)))
        nak = b.wait_for(p.Nak)
        assert nak.code == p.NakCode.IN_FAULT and nak.refers_seq == seq
        b.send(p.ClearFault())
        assert b.wait_for(p.Ack).faults == 0
        seq = b.send(p.SetDuties(duties=(300, 0, 0, 0, 0)))
        assert b.wait_for(p.DutiesAck, pred=lambda m: m.acked_seq == seq).applied[0] == 300


def test_runtime_stall_trips_the_watchdog_even_while_commands_flow():
    with EmulatorProcess() as emu, Board(emu.port) as b:
        b.send(p.SetDuties(duties=(500, 0, 0, 0, 0)))
        b.wait_for(p.DutiesAck, pred=lambda m: m.applied[0] == 500)
        emu.stall(250)
        for _ in range(15):  # the host keeps commanding during the stall: bytes queue up unseen
            b.send(p.SetDuties(duties=(500, 0, 0, 0, 0)))
            time.sleep(0.02)
        t = b.wait_for(p.Telemetry, timeout_s=2.0, pred=lambda m: m.faults != 0)
        assert t.faults & p.FaultFlags.LOOP_OVERRUN
        assert t.worst_loop_us >= 250_000
        _, counts, _ = emu.applied_counts()
        assert not counts.any()


def test_scheduled_stall_from_the_command_line():
    with EmulatorProcess(stall_at_ms=300, stall_ms=200) as emu, Board(emu.port) as b:
        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline:
            b.send(p.SetDuties(duties=(100, 0, 0, 0, 0)))
            time.sleep(0.02)
        b.send(p.RequestTelemetry())
        t = b.wait_for(p.Telemetry, pred=lambda m: m.faults != 0)
        assert t.faults & (p.FaultFlags.COMM_TIMEOUT | p.FaultFlags.LOOP_OVERRUN)
        assert t.applied == (0, 0, 0, 0, 0)


@pytest.mark.parametrize(
    "options", [EmulatorOptions(seed=7, corrupt_rate=0.01), EmulatorOptions(seed=7, drop_rate=0.01)],
    ids=["corrupt_rate", "drop_rate"],
)
def test_injected_faults_never_apply_a_duty_that_was_not_sent(options):
    sent = {(0, 0, 0, 0, 0)}
    with EmulatorProcess(options) as emu, Board(emu.port) as b:
        for i in range(200):  # seq 1..200: no wrap, so last_seq identifies the final request
            d = (i * 13 % 2000, -(i * 7 % 2000), i % 50, 0, 2000 - i)
            sent.add(d)
            b.send(p.SetDuties(duties=d))
            if i % 10 == 0:
                time.sleep(0.002)
        t = None
        for _ in range(10):  # the request itself may be hit by the injection: ask again
            seq = b.send(p.RequestTelemetry())
            try:
                t = b.wait_for(p.Telemetry, timeout_s=0.3, pred=lambda m, seq=seq: m.last_seq == seq)
                break
            except AssertionError:
                continue
        assert t is not None
        _, hist = emu.duty_history()
    applied = {tuple(int(round(v)) for v in row * p.PWM_TOP) for row in hist}
    assert applied <= sent
    assert t.crc_errors + t.framing_errors + t.unknown_messages > 0  # the injection did happen
    assert t.good_frames > 150  # and the stream resynchronized after every hit


def _round_trip_ms(port: str, baud: int, n: int) -> list[float]:
    with Board(port, baud) as b:
        b.send(p.Configure(watchdog_timeout_ms=500, telemetry_period_ms=0, duty_limit=2000))
        b.wait_for(p.ConfigureAck)
        out = []
        for i in range(n):
            t0 = time.perf_counter()
            seq = b.send(p.SetDuties(duties=(i, 0, 0, 0, 0)))
            b.wait_for(p.DutiesAck, pred=lambda m, seq=seq: m.acked_seq == seq)
            out.append((time.perf_counter() - t0) * 1e3)
    return out


def test_baud_pacing_slows_the_round_trip_as_a_uart_would():
    with EmulatorProcess(baud=115200) as emu:
        paced = statistics.median(_round_trip_ms(emu.port, 115200, 15))
    with EmulatorProcess(baud=0) as emu:
        unpaced = statistics.median(_round_trip_ms(emu.port, 115200, 15))
    wire_ms = (16 + 18) * 10 / 115200 * 1e3  # set_duties + duties_ack frames, 10 bits per byte
    assert paced >= wire_ms * 0.95
    assert unpaced < paced


def test_host_can_close_and_reopen_the_port():
    with EmulatorProcess() as emu:
        for _ in range(2):
            with Board(emu.port) as b:
                b.send(p.Identify())
                assert b.wait_for(p.IdentifyReply).spec_hash == p.SPEC_HASH


def test_hardware_watchdog_emulation_resets_and_reports_the_cause():
    with EmulatorProcess(hw_watchdog_ms=150) as emu, Board(emu.port) as b:
        b.send(p.SetDuties(duties=(700, 0, 0, 0, 0)))
        b.wait_for(p.DutiesAck, pred=lambda m: m.applied[0] == 700)
        emu.stall(300)
        time.sleep(0.4)
        b.send(p.Identify())
        reply = b.wait_for(p.IdentifyReply, timeout_s=2.0)
        assert reply.reset_cause == p.ResetCause.WATCHDOG
        _, counts, faults = emu.applied_counts()
        assert not counts.any() and faults == 0  # a fresh boot: coils off, nothing latched


def test_report_spec_makes_the_board_look_like_other_firmware():
    with EmulatorProcess(report_spec=(2, 1, 0xDEADBEEF)) as emu, Board(emu.port) as b:
        b.send(p.Identify())
        reply = b.wait_for(p.IdentifyReply)
    assert (reply.protocol_major, reply.protocol_minor, reply.spec_hash) == (2, 1, 0xDEADBEEF)


def test_rx_ring_overrun_is_counted_when_the_host_outruns_the_baud_rate():
    with EmulatorProcess(baud=9600) as emu, Board(emu.port, 9600) as b:
        b.ser.write(p.encode(p.RequestTelemetry(), 1) * 200)  # 1200 bytes at once: > 256-byte ring
        time.sleep(0.5)
        b.ser.reset_input_buffer()
        b.dec = p.FrameDecoder()
        seq = b.send(p.RequestTelemetry())
        t = b.wait_for(p.Telemetry, timeout_s=3.0, pred=lambda m: m.last_seq == seq)
    assert t.overruns > 0
    assert t.good_frames >= 40  # what fit in the ring was still decoded


def test_bad_settings_raise_clear_errors():
    with pytest.raises(EmulatorError, match="drop_rate"):
        EmulatorProcess(drop_rate=1.5)
    with pytest.raises(EmulatorError, match="baud"):
        EmulatorProcess(baud=-1)
    with pytest.raises(EmulatorError, match="report_spec"):
        EmulatorProcess(report_spec=(1, 0, -5))


def test_pentabot_emulate_prints_the_device_path_first():
    proc = subprocess.Popen(
        [sys.executable, "-m", "pentabot.cli", "emulate", "--baud", "1000000"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert proc.stdout is not None
    try:
        line = proc.stdout.readline().decode().strip()
        assert line.startswith("/dev/pts/")
        with Board(line, 1000000) as b:
            b.send(p.Identify())
            assert b.wait_for(p.IdentifyReply).protocol_major == p.PROTOCOL_VERSION[0]
    finally:
        proc.terminate()
        proc.wait(timeout=5)
    bad = subprocess.run(
        [sys.executable, "-m", "pentabot.cli", "emulate", "--drop-rate", "2"], capture_output=True, text=True
    )
    assert bad.returncode == 2 and "--drop-rate" in bad.stderr and "Traceback" not in bad.stderr
