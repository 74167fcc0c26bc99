"""The UART0 baud rate of the real firmware in simavr: 115200 by default, 1 Mbaud as a build
option (PENTABOT_BAUD=1000000). simavr times each received byte from the UBRR0/U2X0 the
firmware programmed, so the byte spacing in its events log is the baud rate the board runs at."""

from __future__ import annotations

import statistics
import subprocess
import time

import pytest
import serial

from pentabot import protocol as proto
from pentabot.firmware.simavr import BUILD, CPU_HZ, SimavrProcess, frames_received, read_events

from conftest import ROOT

pytestmark = pytest.mark.avr


def identify_and_byte_cycles(elf, tmp_path) -> tuple[proto.IdentifyReply, float]:
    sim = SimavrProcess(elf, events_path=tmp_path / "events.txt", log_path=tmp_path / "harness.log")
    sim.start()
    try:
        ser = serial.Serial(sim.port, 115200, timeout=0.02)  # a pty ignores the rate
        dec = proto.FrameDecoder()
        reply = None
        deadline = time.monotonic() + 30
        while reply is None and time.monotonic() < deadline:
            ser.write(proto.encode(proto.Identify(), 7))
            t_retry = time.monotonic() + 1.0
            while reply is None and time.monotonic() < t_retry:
                reply = next((m for _s, m in dec.feed(ser.read(256)) if isinstance(m, proto.IdentifyReply)), None)
        ser.close()
    finally:
        sim.stop()
    assert reply is not None, "no identify_reply"
    events = read_events(tmp_path / "events.txt")
    end = next(c for c, _seq, m in frames_received(events) if isinstance(m, proto.Identify))
    rx = [e.cycle for e in events if e.kind == "rx" and e.cycle <= end][-6:]  # the identify frame's bytes
    return reply, statistics.median(b - a for a, b in zip(rx, rx[1:], strict=False))


@pytest.mark.parametrize("baud", [115200, 1000000])
def test_uart_runs_at_the_built_baud_rate(build_target, tmp_path, baud):
    build_target("simavr")
    if baud != 115200:
        proc = subprocess.run(["make", "-C", str(ROOT / "firmware"), f"BUILD={BUILD}", f"PENTABOT_BAUD={baud}", "avr"],
                              capture_output=True, text=True)
        assert proc.returncode == 0, proc.stdout + proc.stderr
    elf = BUILD / ("avr" if baud == 115200 else f"avr-{baud}") / "pentabot.elf"
    reply, cycles = identify_and_byte_cycles(elf, tmp_path)
    assert reply.spec_hash == proto.SPEC_HASH
    # UBRR with U2X: 115200 -> UBRR 16 -> 117647 baud (+2.1 %, as Arduino); 1 Mbaud -> UBRR 1, exact.
    actual_baud = {115200: CPU_HZ / 8 / 17, 1000000: 1_000_000}[baud]
    bits = cycles / CPU_HZ * actual_baud  # simavr counts 11 bit times per 8N1 byte
    assert 10 <= bits <= 11.5, f"{cycles} cycles per byte = {bits:.2f} bit times at {actual_baud:.0f} baud"
