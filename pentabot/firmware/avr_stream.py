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
    set_duties_pass_cycles: list[int] = field(default_factory=list)  # the pass that applied each frame
    frame_to_ocr_cycles: list[int] = field(default_factory=list)  # frame's last byte -> its first OCR write
    worst_pass_cycles: int = 0
    mean_pass_cycles: float = 0.0
    sim_s: float = 0.0

    @property
    def lost(self) -> int:
        """set_duties frames fed that were not acknowledged."""
        return self.frames_fed - self.acks

    @property
    def overruns(self) -> int:
        return self.telemetry.overruns if self.telemetry else -1


def _board_output(events: list[Event]) -> list[tuple[int, proto.Message]]:
    """Frames the AVR sent: (cycle of the frame's last byte, message)."""
    dec = proto.FrameDecoder()
    out = []
    for e in events:
        if e.kind == "tx":
            out += [(e.cycle, m) for _s, m in dec.feed(bytes([e.args[0]]))]
    return out


def _pass_at(passes: list[tuple[int, int]], starts: list[int], cycle: int) -> int | None:
    j = bisect.bisect_right(starts, cycle) - 1
    if j >= 0 and passes[j][0] <= cycle < passes[j][0] + passes[j][1]:
        return passes[j][1]
    return None


def run_stream(data: bytes, baud: int, period_us: float, duration_ms: float, *, frames_fed: int,
               elf: Path | None = None, work: Path | None = None) -> StreamResult:
    """Feed `data` (one frame per period_us, or back to back if 0) and collect the figures."""
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = work or Path(tmp_name)
        stream = tmp / "stream.bin"
        stream.write_bytes(data)
        sim = SimavrProcess(
            elf or elf_for_baud(baud), events_path=tmp / "events.txt", summary_path=tmp / "summary.json",
            log_path=tmp / "harness.log", duration_ms=duration_ms, realtime=False, log_passes_from=0,
            inject_path=stream, inject_period_us=period_us, inject_at_ms=BOOT_MS,
        )
        sim.start()
        sim.wait(timeout_s=600)
        summary = sim.stop() or {}
        events = read_events(tmp / "events.txt")
    sent = _board_output(events)
    acks = [m for _c, m in sent if isinstance(m, proto.DutiesAck)]
    tele = [m for _c, m in sent if isinstance(m, proto.Telemetry)]
    naks: dict[int, int] = {}
    for _c, m in sent:
        if isinstance(m, proto.Nak):
            naks[m.code] = naks.get(m.code, 0) + 1
    got = [(c, m) for c, _s, m in frames_received(events) if isinstance(m, proto.SetDuties)]
    passes = sorted((e.cycle, e.args[0]) for e in events if e.kind == "pass")
    starts = [c for c, _n in passes]
    ocr = sorted(e.cycle for e in events if e.kind == "ocr")
    pass_cycles, latency = [], []
    for cycle, _m in got:
        i = bisect.bisect_right(ocr, cycle)
        if i < len(ocr) and ocr[i] - cycle < CPU_HZ // 1000:
            latency.append(ocr[i] - cycle)
            n = _pass_at(passes, starts, ocr[i])
            if n is not None:
                pass_cycles.append(n)
    seqs = [a.acked_seq for a in acks]
    in_order = all((b - a) & 0xFF == 1 for a, b in zip(seqs, seqs[1:], strict=False))
    return StreamResult(
        frames_fed=frames_fed, frames_received=len(got), acks=len(acks), acked_in_order=in_order,
        telemetry=tele[-1] if tele else None, naks=naks, set_duties_pass_cycles=pass_cycles,
        frame_to_ocr_cycles=latency, worst_pass_cycles=int(summary.get("loop_max_cycles", 0)),
        mean_pass_cycles=float(summary.get("loop_mean_cycles", 0.0)), sim_s=float(summary.get("sim_s", 0.0)),
    )


def stream_set_duties(n: int, rate_hz: float, baud: int, elf: Path | None = None) -> StreamResult:
    """N set_duties at rate_hz into the image built for `baud`; the run ends 60 ms after the last."""
    data, _ = set_duties_stream(n)
    duration_ms = BOOT_MS + n * 1000.0 / rate_hz + 60.0
    return run_stream(data, baud, 1e6 / rate_hz, duration_ms, frames_fed=n, elf=elf)


def median(values: list[int]) -> float:
    return float(statistics.median(values)) if values else float("nan")
