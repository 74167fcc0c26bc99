"""The AVR hardware watchdog on the real firmware in simavr: a hung main loop (injected by the
harness: the CPU jumps into avr-libc's `_exit`, interrupts off) resets the board, the coils go
off, and the board boots again (the .init3 code stops the watchdog that a watchdog reset leaves
running) and reports the watchdog as its reset cause.
"""

from __future__ import annotations

import time

import pytest
import serial

from pentabot import protocol as proto
from pentabot.firmware.simavr import CPU_HZ, DEFAULT_ELF, SimavrProcess, elf_symbol, read_events
from pentabot.firmware.vcd import parse_vcd
from test_simavr_firmware import COIL_PIN_MASKS, coil_pins_made_outputs

pytestmark = pytest.mark.avr

# Simulated ms; simavr now keeps up with the wall clock, so this is also the host's time to get
# its configure and set_duties in on a loaded machine (the 2 s communication timeout it
# configures must not trip before the hang either).
HANG_AT_MS = 1500
WALL_TIMEOUT_S = 30.0
DUTIES = (800, 0, 0, 0, -1200)


def wait_for(ser, dec, pred, what):
    deadline = time.monotonic() + WALL_TIMEOUT_S
    while time.monotonic() < deadline:
        for _seq, msg in dec.feed(ser.read(256)):
            if pred(msg):
                return msg
    raise AssertionError(f"no {what} within {WALL_TIMEOUT_S} s")


@pytest.fixture(scope="module")
def hung_run(build_target, tmp_path_factory):
    build_target("simavr")
    out = tmp_path_factory.mktemp("simavr_wdt")
    sim = SimavrProcess(
        vcd_path=out / "pins.vcd",
        events_path=out / "events.txt",
        log_path=out / "harness.log",
        hang_at_ms=HANG_AT_MS,
        hang_pc=elf_symbol(DEFAULT_ELF, "_exit"),
    )
    sim.start()
    replies = {}
    try:
        ser = serial.Serial(sim.port, 115200, timeout=0.02)
        dec = proto.FrameDecoder()
        wait_for(ser, dec, lambda m: isinstance(m, proto.Telemetry), "boot telemetry")
        # A long communication timeout, so only the hardware watchdog can act during the hang.
        ser.write(proto.encode(proto.Configure(watchdog_timeout_ms=2000, telemetry_period_ms=20, duty_limit=1999), 1))
        wait_for(ser, dec, lambda m: isinstance(m, proto.ConfigureAck), "configure_ack")
        ser.write(proto.encode(proto.SetDuties(duties=DUTIES), 2))
        before = wait_for(ser, dec, lambda m: isinstance(m, proto.Telemetry) and m.applied == DUTIES, "duties applied")
        # The reboot shows as telemetry whose uptime starts again from zero.
        last = [before.uptime_ms]

        def rebooted(m) -> bool:
            if not isinstance(m, proto.Telemetry):
                return False
            went_back, last[0] = m.uptime_ms < last[0], m.uptime_ms
            return went_back

        wait_for(ser, dec, rebooted, "telemetry after the reset")
        ser.write(proto.encode(proto.Identify(), 3))
        replies["identify"] = wait_for(
            ser, dec, lambda m: isinstance(m, proto.IdentifyReply), "identify after the reset"
        )
        ser.close()
    finally:
        sim.stop()
    return parse_vcd(out / "pins.vcd"), read_events(out / "events.txt"), replies


def test_hung_loop_is_reset_by_the_hardware_watchdog(hung_run):
    _trace, events, _ = hung_run
    hang = next(e for e in events if e.kind == "hang")
    resets = [e for e in events if e.kind == "reset" and e.cycle > hang.cycle]
    assert resets, "the hung firmware was never reset"
    delay_ms = (resets[0].cycle - hang.cycle) / CPU_HZ * 1e3
    assert 55.0 <= delay_ms <= 75.0, f"watchdog reset {delay_ms:.1f} ms after the hang (WDTO_60MS)"
    # One reset, not a reset loop: the boot code stopped the watchdog the reset left running.
    assert len(resets) == 1
    # ... and the boot code drove the coil pins low again within microseconds.
    when = coil_pins_made_outputs(events, resets[0].cycle)
    assert set(when) == set(COIL_PIN_MASKS) and max(when.values()) - resets[0].cycle < 100


def test_coils_off_after_the_watchdog_reset(hung_run):
    trace, events, _ = hung_run
    reset = next(e for e in events if e.kind == "reset")
    t_reset = trace.to_units(reset.cycle / CPU_HZ)
    for ch, duty in enumerate(DUTIES):
        sig = trace[f"pwm{ch}"]
        if duty:
            # PWM is hardware: it ran on through the hang, up to the reset ...
            assert sig.edges(True, t_reset - trace.to_units(0.002), t_reset), f"pwm{ch} stopped before the reset"
        # ... and never after it.
        assert not sig.edges(True, t_reset), f"pwm{ch} pulsed after the watchdog reset"


def test_reset_cause_watchdog_reported_after_reboot(hung_run):
    _, _, replies = hung_run
    r = replies["identify"]
    assert r.reset_cause & proto.ResetCause.WATCHDOG
    assert r.watchdog_timeout_ms == proto.DEFAULT_WATCHDOG_TIMEOUT_MS  # a clean boot: defaults again
