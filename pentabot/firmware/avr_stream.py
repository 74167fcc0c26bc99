"""Streams of frames into the real AVR firmware in simavr, timed in simulated time.

`stream_set_duties` has the harness itself feed N set_duties frames at a fixed rate (or any
byte stream back to back) into UART0 of the image built for a baud rate, runs the simulation
as fast as the machine allows (no wall-clock pacing: the figures are the same on a loaded
machine), and reads back from the harness's events log what the board received, applied and
answered: the figures of `pentabot bench avr` and of the simavr rate tests.
"""

from __future__ import annotations

import bisect
import statistics
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from pentabot import protocol as proto
from pentabot.firmware.simavr import BUILD, CPU_HZ, Event, SimavrProcess, frames_received, read_events

BOOT_MS = 10.0  # the harness starts feeding after this (the firmware is up after ~1 ms)
# ATmega2560 interrupt vectors (datasheet table 14-1): the UART's receive and data-register-empty
VECTOR_USART0_RX, VECTOR_USART0_UDRE = 25, 26

# What the set_duties figures count (`pentabot bench avr` prints this):
PASS_DEFINITION = (
    "set_duties pass = main-line cycles from the frame complete in the RX ring (its 0x00 "
    "received) to its duties_ack queued in the TX ring (the UDRE interrupt enabled), interrupts "
    "excluded; ISR = the RX interrupts of the frame's bytes + the UDRE interrupts that send its "
    "ack; all-in = awake cycles per frame above the idle firmware's (everything the frame cost)"
)


def elf_for_baud(baud: int) -> Path:
    """The AVR image built for `baud` (make -C firmware avr PENTABOT_BAUD=...)."""
    return BUILD / ("avr" if baud == 115200 else f"avr-{baud}") / "pentabot.elf"


def set_duties_stream(n: int, first_seq: int = 1) -> tuple[bytes, list[tuple[int, ...]]]:
    """N set_duties frames with changing duties (every channel, both signs, full drive) and
    consecutive seqs; returns the bytes and the duties in order."""
    out, duties = [], []
    for i in range(n):
        d = 100 + (i * 37) % 1800
        counts = (d, -d, d // 2, proto.PWM_TOP if i % 2 else 1500, 2000 - d)  # full drive every other frame
        duties.append(counts)
        out.append(proto.encode(proto.SetDuties(duties=counts), (first_seq + i) & 0xFF))
    return b"".join(out), duties


@dataclass
class StreamResult:
    """What one simulated run showed; cycles are CPU cycles at 16 MHz."""

    frames_fed: int
    frames_received: int  # set_duties frames the UART received intact
    acks: int  # duties_acks the board sent for them
    acked_in_order: bool
    telemetry: proto.Telemetry | None  # the last telemetry frame (counters)
    naks: dict[int, int] = field(default_factory=dict)
    # per acknowledged set_duties (PASS_DEFINITION): main-line cycles frame complete -> ack queued
    set_duties_pass_cycles: list[int] = field(default_factory=list)
    rx_isr_cycles: list[int] = field(default_factory=list)  # the RX interrupts of the frame's bytes
    tx_isr_cycles: list[int] = field(default_factory=list)  # the UDRE interrupts that sent its ack
    frame_to_ocr_cycles: list[int] = field(default_factory=list)  # frame's last byte -> its first OCR write
    worst_pass_cycles: int = 0
    mean_pass_cycles: float = 0.0
    sim_s: float = 0.0
    awake_cycles: int = 0  # the whole run's cycles not asleep
    cycles: int = 0

    @property
    def awake_fraction(self) -> float:
        return self.awake_cycles / self.cycles if self.cycles else float("nan")

    @property
    def lost(self) -> int:
        """set_duties frames fed that were not acknowledged."""
        return self.frames_fed - self.acks

    @property
    def overruns(self) -> int:
        return self.telemetry.overruns if self.telemetry else -1

    @property
    def lossless(self) -> bool:
        """Every frame fed was applied and acknowledged in order; no overrun, no dropped reply."""
        t = self.telemetry
        return (self.acks == self.frames_fed and self.acked_in_order and t is not None
                and t.overruns == 0 and t.tx_dropped == 0)


def _board_output(events: list[Event]) -> list[tuple[int, int, proto.Message]]:
    """Frames the AVR sent: (cycle of the frame's first byte, of its last byte, message)."""
    dec = proto.FrameDecoder()
    out = []
    first = None
    for e in events:
        if e.kind == "tx":
            first = e.cycle if first is None else first
            msgs = dec.feed(bytes([e.args[0]]))
            out += [(first, e.cycle, m) for _s, m in msgs]
            if e.args[0] == 0:
                first = None
    return out


class _Isrs:
    """The harness's 'isr' events of one vector, to sum the cycles inside a window."""

    def __init__(self, events: list[Event], vector: int | None = None) -> None:
        isrs = sorted((e.cycle, e.args[1]) for e in events if e.kind == "isr" and vector in (None, e.args[0]))
        self.starts = [c for c, _n in isrs]
        self.cycles = [n for _c, n in isrs]

    def within(self, lo: int, hi: int) -> int:
        """Cycles of the interrupts that began in [lo, hi), clipped at hi."""
        i, j = bisect.bisect_left(self.starts, lo), bisect.bisect_left(self.starts, hi)
        return sum(min(self.cycles[k], hi - self.starts[k]) for k in range(i, j))

    def first_after(self, cycle: int) -> int:
        """Cycles of the first interrupt that began at or after `cycle` (0 if none)."""
        i = bisect.bisect_left(self.starts, cycle)
        return self.cycles[i] if i < len(self.starts) else 0


def _frame_costs(events: list[Event], got: list[tuple[int, proto.SetDuties]],
                 sent: list[tuple[int, int, proto.Message]], baud: int) -> tuple[list[int], list[int], list[int]]:
    """Per acknowledged set_duties: main-line pass cycles, RX-ISR cycles, UDRE-ISR cycles (PASS_DEFINITION)."""
    all_isrs, rx_isrs, tx_isrs = _Isrs(events), _Isrs(events, VECTOR_USART0_RX), _Isrs(events, VECTOR_USART0_UDRE)
    rx_bytes = [e.cycle for e in events if e.kind == "rx"]
    acks = [(c0, c1) for c0, c1, m in sent if isinstance(m, proto.DutiesAck)]
    ack_starts = [c0 for c0, _c1 in acks]
    queued_at = [e.cycle for e in events if e.kind == "txq"]
    byte_cycles = int(10 * CPU_HZ / baud)
    passes, rx_cost, tx_cost = [], [], []
    frame_bytes = len(proto.encode(proto.SetDuties(duties=(0,) * 5), 0))
    for done, _m in got:
        k = bisect.bisect_right(ack_starts, done)
        if k >= len(acks) or acks[k][0] - done > CPU_HZ // 1000:
            continue
        first, last = acks[k]
        q = bisect.bisect_right(queued_at, done)
        queued = queued_at[q] if q < len(queued_at) and queued_at[q] <= first else first
        passes.append(queued - done - all_isrs.within(done, queued))
        j = bisect.bisect_right(rx_bytes, done)
        rx_cost.append(sum(rx_isrs.first_after(c) for c in rx_bytes[max(0, j - frame_bytes):j]))
        tx_cost.append(tx_isrs.within(first - byte_cycles, last + 2 * byte_cycles))
    return passes, rx_cost, tx_cost


def run_stream(data: bytes, baud: int, period_us: float, duration_ms: float, *, frames_fed: int,
               elf: Path | None = None, work: Path | None = None) -> StreamResult:
    """Feed `data` (one frame per period_us, or back to back if 0) and collect the figures."""
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = work or Path(tmp_name)
        stream = tmp / "stream.bin"
        stream.write_bytes(data)
        sim = SimavrProcess(
            elf or elf_for_baud(baud), events_path=tmp / "events.txt", summary_path=tmp / "summary.json",
            log_path=tmp / "harness.log", duration_ms=duration_ms, realtime=False, log_isrs=True,
            inject_path=stream, inject_period_us=period_us, inject_at_ms=BOOT_MS,
        )
        sim.start()
        sim.wait(timeout_s=600)
        summary = sim.stop() or {}
        events = read_events(tmp / "events.txt")
    sent = _board_output(events)
    acks = [m for _c0, _c1, m in sent if isinstance(m, proto.DutiesAck)]
    tele = [m for _c0, _c1, m in sent if isinstance(m, proto.Telemetry)]
    naks: dict[int, int] = {}
    for _c0, _c1, m in sent:
        if isinstance(m, proto.Nak):
            naks[m.code] = naks.get(m.code, 0) + 1
    got = [(c, m) for c, _s, m in frames_received(events) if isinstance(m, proto.SetDuties)]
    ocr = sorted(e.cycle for e in events if e.kind == "ocr")
    latency = []
    for cycle, _m in got:
        i = bisect.bisect_right(ocr, cycle)
        if i < len(ocr) and ocr[i] - cycle < CPU_HZ // 1000:
            latency.append(ocr[i] - cycle)
    pass_cycles, rx_cost, tx_cost = _frame_costs(events, got, sent, baud)
    seqs = [a.acked_seq for a in acks]
    in_order = all((b - a) & 0xFF == 1 for a, b in zip(seqs, seqs[1:], strict=False))
    return StreamResult(
        frames_fed=frames_fed, frames_received=len(got), acks=len(acks), acked_in_order=in_order,
        telemetry=tele[-1] if tele else None, naks=naks, set_duties_pass_cycles=pass_cycles,
        rx_isr_cycles=rx_cost, tx_isr_cycles=tx_cost,
        frame_to_ocr_cycles=latency, worst_pass_cycles=int(summary.get("loop_max_cycles", 0)),
        mean_pass_cycles=float(summary.get("loop_mean_cycles", 0.0)), sim_s=float(summary.get("sim_s", 0.0)),
        awake_cycles=int(summary.get("awake_cycles", 0)), cycles=int(summary.get("cycles", 0)),
    )


def idle_awake_fraction(baud: int, duration_ms: float = 200.0) -> float:
    """Share of the cycles the firmware is awake with nothing to do (no input), after boot."""
    r = run_stream(b"", baud, 0.0, duration_ms, frames_fed=0)
    return r.awake_fraction


def all_in_cycles(r: StreamResult, idle_fraction: float) -> float:
    """Awake cycles per set_duties above the idle firmware's: everything the frames cost."""
    return (r.awake_cycles - idle_fraction * r.cycles) / r.frames_fed if r.frames_fed else float("nan")


def stream_set_duties(n: int, rate_hz: float, baud: int, elf: Path | None = None) -> StreamResult:
    """N set_duties at rate_hz into the image built for `baud`; the run ends 60 ms after the last."""
    data, _ = set_duties_stream(n)
    duration_ms = BOOT_MS + n * 1000.0 / rate_hz + 60.0
    return run_stream(data, baud, 1e6 / rate_hz, duration_ms, frames_fed=n, elf=elf)


def median(values: list[int]) -> float:
    return float(statistics.median(values)) if values else float("nan")


def highest_lossless_rate(baud: int, rates_hz: list[float], n: int = 200) -> tuple[float, dict[float, StreamResult]]:
    """The highest of `rates_hz` (tried in increasing order, stopping at the first loss) at
    which every set_duties was received, applied and acknowledged in order, with no overrun
    and no dropped reply; 0 if none."""
    best, results = 0.0, {}
    for rate in sorted(rates_hz):
        r = stream_set_duties(n, rate, baud)
        results[rate] = r
        if not r.lossless:
            break
        best = rate
    return best, results


def garbage_stream(n_bytes: int, seed: int = 5) -> bytes:
    """Seeded random bytes, zeros included (each ends a frame that fails its checks)."""
    import numpy as np

    return np.random.default_rng(seed).integers(0, 256, size=n_bytes, dtype=np.uint8).tobytes()


@dataclass
class HangResult:
    """A hung main loop (a spin at loop(), interrupts on) while commands keep coming."""

    timeout_ms: int
    coils_off_ms: float  # from the last command the loop applied to every coil pin low
    reset_after_hang_ms: float | None  # when the hardware watchdog reset the board


def coils_off_time(trace, t_from: int) -> int:
    """VCD time at which the last of the PWM and direction pins that were high at t_from fell."""
    pins = [f"pwm{ch}" for ch in range(5)] + [f"in{k}_{ch}" for ch in range(5) for k in (1, 2)]
    falls = [max(trace[p].edges(False, t_from, None), default=t_from) for p in pins if trace[p].value_at(t_from) == "1"]
    if not falls:
        raise ValueError("no coil was driven at that time")
    return max(falls)


def hung_loop_cutoff(timeout_ms: int, hang_at_ms: float = 150.0, work: Path | None = None) -> HangResult:
    """Stream set_duties at 1 kHz (1 Mbaud image) with the given watchdog timeout, hang the
    main loop at hang_at_ms, and time the coils going off from the last applied command."""
    from pentabot.firmware.simavr import elf_symbol
    from pentabot.firmware.vcd import parse_vcd

    settings = proto.Configure(watchdog_timeout_ms=timeout_ms, telemetry_period_ms=20, duty_limit=proto.PWM_TOP)
    frames, _ = set_duties_stream(200, first_seq=1)
    elf = elf_for_baud(1000000)
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = work or Path(tmp_name)
        (tmp / "stream.bin").write_bytes(proto.encode(settings, 0) + frames)
        sim = SimavrProcess(elf, vcd_path=tmp / "pins.vcd", events_path=tmp / "events.txt",
                            log_path=tmp / "harness.log", realtime=False, duration_ms=hang_at_ms + 110,
                            hang_at_ms=hang_at_ms, hang_pc=elf_symbol(elf, "loop"), hang_spin=True,
                            inject_path=tmp / "stream.bin", inject_period_us=1000.0, inject_at_ms=BOOT_MS)
        sim.start()
        sim.wait(timeout_s=600)
        sim.stop()
        events = read_events(tmp / "events.txt")
        trace = parse_vcd(tmp / "pins.vcd")
    hang = next(e.cycle for e in events if e.kind == "hang")
    acks = [c for _c0, c, m in _board_output(events) if isinstance(m, proto.DutiesAck) and c < hang]
    t_off = coils_off_time(trace, trace.to_units(hang / CPU_HZ))
    resets = [e.cycle for e in events if e.kind == "reset" and e.cycle > hang]
    return HangResult(
        timeout_ms=timeout_ms,
        coils_off_ms=(trace.to_s(t_off) - acks[-1] / CPU_HZ) * 1e3,  # the ack leaves in the applying pass
        reset_after_hang_ms=(resets[0] - hang) / CPU_HZ * 1e3 if resets else None,
    )


@dataclass
class BootloaderResult:
    """A watchdog reset of the firmware behind the stock Mega bootloader."""

    reset_causes: list[int]  # identify_reply.reset_cause before and after the reset
    power_on_boot_ms: float  # power-on to the firmware's first byte (through the bootloader)
    recovery_ms: float  # watchdog reset to the firmware's first byte


def bootloader_watchdog_reset(work: Path | None = None) -> BootloaderResult:
    """Power on through the stock stk500v2 image, identify at 0.9 s, hang the loop at 1.0 s,
    identify again at 2.0 s (after the bootloader's ~0.84 s); all in simulated time."""
    from pentabot.firmware.simavr import STOCK_MEGA_BOOTLOADER, elf_symbol

    elf = elf_for_baud(115200)
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = work or Path(tmp_name)
        (tmp / "stream.bin").write_bytes(proto.encode(proto.Identify(), 1) + proto.encode(proto.Identify(), 2))
        sim = SimavrProcess(elf, events_path=tmp / "events.txt", log_path=tmp / "harness.log",
                            bootloader=STOCK_MEGA_BOOTLOADER, realtime=False, duration_ms=2100,
                            hang_at_ms=1000, hang_pc=elf_symbol(elf, "loop"), hang_spin=True,
                            inject_path=tmp / "stream.bin", inject_period_us=1.1e6, inject_at_ms=900)
        sim.start()
        sim.wait(timeout_s=600)
        sim.stop()
        events = read_events(tmp / "events.txt")
    replies = [m for _c0, _c1, m in _board_output(events) if isinstance(m, proto.IdentifyReply)]
    tx = [e.cycle for e in events if e.kind == "tx"]
    reset = next((e.cycle for e in events if e.kind == "reset"), None)
    after = next((c for c in tx if reset is not None and c > reset), None)
    return BootloaderResult(
        reset_causes=[m.reset_cause for m in replies],
        power_on_boot_ms=tx[0] / CPU_HZ * 1e3 if tx else float("nan"),
        recovery_ms=(after - reset) / CPU_HZ * 1e3 if reset is not None and after is not None else float("nan"),
    )
