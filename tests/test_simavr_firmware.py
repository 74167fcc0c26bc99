"""The real AVR firmware image in simavr: identify over the pty, PWM frequency and duty from the
VCD pin trace, the communication watchdog's timing in simulated time, and command latency.

One scripted session (about 0.5 s of simulated time) feeds every test in this file; all timing
is taken from the harness's simulated-time stamps, never from the host's clock, so a slow or
loaded machine changes nothing but the wall time.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import pytest
import serial

from pentabot import protocol as proto
from pentabot.firmware.simavr import CPU_HZ, DEFAULT_ELF, SimavrProcess, elf_symbol, frames_received, read_events
from pentabot.firmware.vcd import measure_pwm, parse_vcd

pytestmark = pytest.mark.avr

TICK_S = 8 / CPU_HZ  # one Timer3/Timer4 count at prescaler 8
D1 = (1000, -500, 1, 1999, 37)  # mid, reversed, the smallest, the largest below full, small
D2 = (-1500, 0, 0, 2000, 250)  # sent after configure(watchdog 30 ms); 2000 = full drive
SHORT_TIMEOUT_MS = 30
WALL_TIMEOUT_S = 30.0  # per step; simavr may run several times slower than real time here


@dataclass
class Session:
    """What the scripted host saw, and what the harness recorded."""

    replies: list[proto.Message] = field(default_factory=list)
    identify: proto.IdentifyReply | None = None
    tripped: list[proto.Telemetry] = field(default_factory=list)
    trace: object = None
    events: list = field(default_factory=list)
    frames: list = field(default_factory=list)
    summary: dict | None = None


class Host:
    """A minimal scripted host on the pty: send a message, wait for a matching reply."""

    def __init__(self, port: str) -> None:
        self.ser = serial.Serial(port, 115200, timeout=0.02)
        self.dec = proto.FrameDecoder()
        self.seq = 0
        self.seen: list[proto.Message] = []

    def send(self, msg: proto.Message) -> int:
        self.seq = (self.seq + 1) & 0xFF
        self.ser.write(proto.encode(msg, self.seq))
        return self.seq

    def wait_for(self, pred, what: str) -> proto.Message:
        deadline = time.monotonic() + WALL_TIMEOUT_S
        while time.monotonic() < deadline:
            for _seq, msg in self.dec.feed(self.ser.read(256)):
                self.seen.append(msg)
                if pred(msg):
                    return msg
        recent = ", ".join(type(m).__name__ for m in self.seen[-8:]) or "nothing"
        raise AssertionError(
            f"no {what} from the simavr firmware within {WALL_TIMEOUT_S} s "
            f"(received {len(self.seen)} messages, the last: {recent}; decoder {self.dec.counters})"
        )

    def wait_uptime_past(self, uptime_ms: int) -> None:
        """Wait (on the board's own clock) until a telemetry frame reports uptime >= uptime_ms."""
        self.wait_for(
            lambda m: isinstance(m, proto.Telemetry) and m.uptime_ms >= uptime_ms, f"telemetry at {uptime_ms} ms"
        )


def is_telemetry(m) -> bool:
    return isinstance(m, proto.Telemetry)


@pytest.fixture(scope="module")
def session(build_target, tmp_path_factory) -> Session:
    build_target("simavr")
    out = tmp_path_factory.mktemp("simavr")
    sim = SimavrProcess(
        vcd_path=out / "pins.vcd",
        events_path=out / "events.txt",
        summary_path=out / "summary.json",
        log_path=out / "harness.log",
        stack_from=elf_symbol(DEFAULT_ELF, "_end"),
    )
    s = Session()
    sim.start()
    try:
        host = Host(sim.port)
        host.wait_for(is_telemetry, "boot telemetry")  # periodic telemetry: the firmware runs
        host.send(proto.Identify())
        s.identify = host.wait_for(lambda m: isinstance(m, proto.IdentifyReply), "identify_reply")

        host.send(proto.SetDuties(duties=D1))
        host.wait_for(lambda m: isinstance(m, proto.DutiesAck) and m.applied == D1, "duties_ack of the duties")
        trip = host.wait_for(lambda m: is_telemetry(m) and m.faults & proto.FaultFlags.COMM_TIMEOUT, "comm_timeout")
        s.tripped.append(trip)
        host.wait_uptime_past(trip.uptime_ms + 20)

        host.send(proto.ClearFault())
        host.wait_for(lambda m: isinstance(m, proto.Ack) and m.faults == 0, "ack of clear_fault")
        host.send(proto.Configure(watchdog_timeout_ms=SHORT_TIMEOUT_MS, telemetry_period_ms=20, duty_limit=2000))
        host.wait_for(lambda m: isinstance(m, proto.ConfigureAck), "configure_ack")
        host.send(proto.SetDuties(duties=D2))
        host.wait_for(lambda m: isinstance(m, proto.DutiesAck) and m.applied == D2, "duties_ack of the second duties")
        trip = host.wait_for(
            lambda m: is_telemetry(m) and m.faults & proto.FaultFlags.COMM_TIMEOUT, "second comm_timeout"
        )
        s.tripped.append(trip)
        host.wait_uptime_past(trip.uptime_ms + 20)
        host.ser.close()
        s.replies = host.seen
    finally:
        s.summary = sim.stop()
    s.trace = parse_vcd(out / "pins.vcd")
    s.events = read_events(out / "events.txt")
    s.frames = frames_received(s.events)
    return s


def set_duties_frames(s: Session) -> list[tuple[int, int, proto.SetDuties]]:
    frames = [f for f in s.frames if isinstance(f[2], proto.SetDuties)]
    assert [f[2].duties for f in frames] == [D1, D2], "the AVR did not receive both set_duties frames"
    return frames


def test_identify_over_the_pty(session):
    r = session.identify
    assert (r.protocol_major, r.protocol_minor) == proto.PROTOCOL_VERSION
    assert r.spec_hash == proto.SPEC_HASH
    assert r.channels == proto.CHANNELS == 5
    assert r.pwm_frequency_hz == 1000 and r.pwm_top == 2000
    assert r.watchdog_timeout_ms == proto.DEFAULT_WATCHDOG_TIMEOUT_MS
    assert r.reset_cause & proto.ResetCause.POWER_ON  # simavr starts from a power-on reset


def test_pwm_frequency_and_duty_from_the_vcd(session):
    t_frame = set_duties_frames(session)[0][0] / CPU_HZ
    # Whole periods only, after the new duty took effect and well before the watchdog.
    window = (t_frame + 0.003, t_frame + 0.090)
    for ch, duty in enumerate(D1):
        m = measure_pwm(session.trace, f"pwm{ch}", *window)
        assert m.periods >= 80
        assert abs(m.frequency_hz - 1000.0) <= 5.0, f"channel {ch}: {m.frequency_hz:.3f} Hz"
        high_counts = m.high_s / TICK_S
        assert abs(high_counts - abs(duty)) <= 1.0, f"channel {ch}: high {high_counts:.2f} counts, commanded {duty}"


def test_direction_pins_follow_the_sign(session):
    trace = session.trace
    t_mid = trace.to_units(set_duties_frames(session)[0][0] / CPU_HZ + 0.050)
    for ch, duty in enumerate(D1):
        assert trace[f"in1_{ch}"].value_at(t_mid) == ("1" if duty > 0 else "0"), f"channel {ch} IN1"
        assert trace[f"in2_{ch}"].value_at(t_mid) == ("1" if duty < 0 else "0"), f"channel {ch} IN2"


def test_zero_duty_channels_stay_low(session):
    """A zero duty is a pin held low: no one-tick spikes (fast PWM with OCR = 0 would give them)."""
    trace = session.trace
    t_frame = set_duties_frames(session)[1][0] / CPU_HZ
    t0, t1 = trace.to_units(t_frame + 0.002), trace.to_units(t_frame + 0.025)
    for ch, duty in enumerate(D2):
        if duty == 0:
            sig = trace[f"pwm{ch}"]
            assert sig.value_at(t0) == "0" and not sig.edges(True, t0, t1), f"channel {ch} pulsed at duty 0"
    m = measure_pwm(trace, "pwm0", t_frame + 0.002, t_frame + 0.025)
    assert abs(m.high_s / TICK_S - 1500) <= 1.0
    assert trace["in2_0"].value_at(t1) == "1" and trace["in1_0"].value_at(t1) == "0"


def test_full_drive_is_high_the_whole_period(session):
    """A duty of 2000 counts (+-1 from the host) is exact full drive: the pin never falls."""
    trace = session.trace
    t_frame = set_duties_frames(session)[1][0] / CPU_HZ
    t0, t1 = trace.to_units(t_frame + 0.002), trace.to_units(t_frame + 0.025)
    assert D2[3] == proto.PWM_TOP
    assert trace["pwm3"].value_at(t0) == "1" and not trace["pwm3"].edges(False, t0, t1)
    assert trace["in1_3"].value_at(t0) == "1"


def _coils_off_time(trace, t_after: int, t_before: int | None) -> int:
    """When the last direction pin fell in [t_after, t_before) (the cut drops them all at once)."""
    falls = []
    for ch in range(5):
        for pin in (f"in1_{ch}", f"in2_{ch}"):
            falls += trace[pin].edges(False, t_after, t_before)
    assert falls, "no direction pin went low: the coils were never turned off"
    return max(falls)


@pytest.mark.parametrize("which, timeout_ms", [(0, proto.DEFAULT_WATCHDOG_TIMEOUT_MS), (1, SHORT_TIMEOUT_MS)])
def test_watchdog_turns_the_coils_off_in_time(session, which, timeout_ms):
    """Coils off between the timeout and timeout + 2 ms after the last valid frame (simulated time)."""
    trace = session.trace
    frames = set_duties_frames(session)
    t_frame_s = frames[which][0] / CPU_HZ
    t_frame = trace.to_units(t_frame_s)
    # Up to the next frame, or to the end (None: the VCD ends at its last change, maybe the cut).
    t_next = trace.to_units(frames[which + 1][0] / CPU_HZ) if which + 1 < len(frames) else None
    t_off = _coils_off_time(trace, t_frame + trace.to_units(0.001), t_next)
    delay_ms = trace.to_s(t_off - t_frame) * 1e3
    assert timeout_ms <= delay_ms <= timeout_ms + 2.0, f"coils went off {delay_ms:.3f} ms after the last frame"
    for ch in range(5):
        sig = trace[f"pwm{ch}"]
        assert sig.value_at(t_off) == "0" and not sig.edges(True, t_off, t_next), f"pwm{ch} pulsed after the trip"
    # ... and PWM was still running until shortly before the trip (it did not stop early).
    last_rise = max(max(trace[f"pwm{ch}"].edges(True, t_frame, t_off), default=0) for ch in range(5))
    assert trace.to_s(t_off - last_rise) <= 0.0011
    assert session.tripped[which].applied == (0, 0, 0, 0, 0)


def test_new_duties_reach_the_pwm_registers_within_a_millisecond(session):
    for cycle, _seq, msg in set_duties_frames(session):
        writes = [e for e in session.events if e.kind == "ocr" and cycle < e.cycle < cycle + CPU_HZ // 1000]
        written = {e.args[0] for e in writes}
        assert written == {ch for ch, d in enumerate(msg.duties) if d != 0}, f"OCR writes {writes}"
        final = {e.args[0]: e.args[1] for e in writes}  # a reversal parks OCR at 0 first
        for ch, ocr in final.items():
            # high for OCR + 1 ticks; full drive holds the pin high by its port bit, OCR parked at 0
            assert ocr == (0 if abs(msg.duties[ch]) == proto.PWM_TOP else abs(msg.duties[ch]) - 1)


def test_main_loop_never_blocks(session):
    """The loop sleeps between passes but passes at least once per 1 ms tick (and per frame)."""
    s = session.summary
    assert s is not None and s["loop_passes"] >= 0.9 * s["sim_s"] * 1000, s
    # Well under the 60 ms hardware watchdog and the 10 ms control period.
    assert s["loop_max_cycles"] < 2 * CPU_HZ // 1000, f"worst pass {s['loop_max_cycles']} cycles"


def test_stack_stays_within_the_ram_budgets_reserve(session):
    """avr.mk budgets static RAM to 6 KiB of 8 so that 2 KiB remain for the stack: check it is enough."""
    deepest = session.summary["stack_max_bytes"]
    assert 0 < deepest < 2048, f"stack went {deepest} bytes deep"


# The coil pins per port (firmware/board/pins.h): PWM on PE3-5 and PH3-4, IN1/IN2 on PA0-7, PC6-7.
COIL_PIN_MASKS = {"E": 0x38, "H": 0x18, "A": 0xFF, "C": 0xC0}


def coil_pins_made_outputs(events, after_cycle: int) -> dict[str, int]:
    """Cycle at which each port's coil pins first became outputs after `after_cycle`."""
    when = {}
    for e in events:
        if e.kind == "ddr" and e.cycle >= after_cycle:
            port = chr(e.args[0])
            if port in COIL_PIN_MASKS and port not in when and e.args[1] & COIL_PIN_MASKS[port] == COIL_PIN_MASKS[port]:
                when[port] = e.cycle
    return when


def test_coils_off_first_thing_at_power_up(session):
    """Every coil pin is an output driven low within a few cycles of reset, long before the
    Arduino core or the timers start (the boot code runs in .init3)."""
    when = coil_pins_made_outputs(session.events, 0)
    assert set(when) == set(COIL_PIN_MASKS)
    first_timer_setup = min(e.cycle for e in session.events if e.kind == "tccra")
    assert max(when.values()) < 100 < first_timer_setup  # 100 cycles = 6.25 us
    for ch in range(5):
        for pin in (f"pwm{ch}", f"in1_{ch}", f"in2_{ch}"):
            assert session.trace[pin].value_at(session.trace.to_units(10e-6)) == "0", pin
