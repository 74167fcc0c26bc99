"""Host-side statistics of a serial link: frame counts, errors seen by the host, round trips."""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass, field

import numpy as np


@dataclass
class LinkStatsSnapshot:
    """A consistent copy of the link counters at one instant (safe to read without locks)."""

    frames_sent: int = 0
    frames_received: int = 0
    bytes_sent: int = 0
    bytes_received: int = 0
    crc_errors: int = 0  # frames the host's decoder rejected for a bad CRC
    framing_errors: int = 0  # bad COBS / too short / too long, as seen by the host
    unknown_messages: int = 0  # frames with a good CRC but a message id the host does not know
    naks: int = 0  # NAKs received from the board
    duties_clamped: int = 0  # duties the host clipped to [-1, 1] before sending
    sends_dropped: int = 0  # set_duties calls made while the link was down
    reconnects: int = 0  # successful reconnections after a lost link
    duties_sent: int = 0  # set_duties frames written
    duties_acked: int = 0  # duties_ack frames received (one per set_duties the board applied)
    rtt_count: int = 0  # round trips measured (set_duties -> the duties_ack echoing its seq)
    rtt_p50_ms: float = float("nan")
    rtt_p99_ms: float = float("nan")
    rtt_max_ms: float = float("nan")
    naks_by_code: dict[str, int] = field(default_factory=dict)

    def lines(self) -> list[str]:
        """Human-readable lines for `pentabot board info` and logs."""
        out = [
            f"frames sent {self.frames_sent}  received {self.frames_received}  "
            f"(bytes {self.bytes_sent} / {self.bytes_received})",
            f"host-side errors: crc {self.crc_errors}  framing {self.framing_errors}  "
            f"unknown {self.unknown_messages}",
            f"naks {self.naks}" + (f" {self.naks_by_code}" if self.naks_by_code else ""),
            f"host clamps {self.duties_clamped}  dropped sends {self.sends_dropped}  "
            f"reconnects {self.reconnects}",
            f"set_duties sent {self.duties_sent}  acked {self.duties_acked}",
        ]
        if self.rtt_count:
            out.append(
                f"round trip over {self.rtt_count}: p50 {self.rtt_p50_ms:.3f} ms  "
                f"p99 {self.rtt_p99_ms:.3f} ms  max {self.rtt_max_ms:.3f} ms"
            )
        return out


class LinkStats:
    """Thread-safe counters updated by the link's writer and reader; `snapshot()` reads them.

    Round-trip times are kept in a ring of the last `rtt_window` samples (seconds).
    """

    def __init__(self, rtt_window: int = 10000):
        self._lock = threading.Lock()
        self._rtt_s: deque[float] = deque(maxlen=rtt_window)
        self._c = LinkStatsSnapshot()
        self._rtt_total = 0

    def add(self, **increments: int) -> None:
        """Add to named counters, e.g. `add(frames_sent=1, bytes_sent=12)`."""
        with self._lock:
            for name, value in increments.items():
                setattr(self._c, name, getattr(self._c, name) + value)

    def add_sent(self, n_bytes: int, duties: bool) -> None:
        """One frame written (`duties`: a set_duties): `add(frames_sent=1, bytes_sent=n_bytes,
        duties_sent=int(duties))` without its keyword dict and attribute look-ups (every cycle)."""
        with self._lock:
            c = self._c
            c.frames_sent += 1
            c.bytes_sent += n_bytes
            if duties:
                c.duties_sent += 1

    def add_received(self, n_bytes: int, n_frames: int, crc: int, framing: int, unknown: int) -> None:
        """One read from the port: `add(bytes_received=n_bytes, frames_received=n_frames)` and
        `set_decoder_errors(crc, framing, unknown)` under one lock (the reader, every reply)."""
        with self._lock:
            c = self._c
            c.bytes_received += n_bytes
            c.frames_received += n_frames
            c.crc_errors, c.framing_errors, c.unknown_messages = crc, framing, unknown

    def add_ack(self, rtt_s: float | None) -> None:
        """One duties_ack received, with its round trip when the frame it answers was timed:
        `add(duties_acked=1)` and `add_rtt(rtt_s)` under one lock."""
        with self._lock:
            self._c.duties_acked += 1
            if rtt_s is not None:
                self._rtt_s.append(rtt_s)
                self._rtt_total += 1

    def set_decoder_errors(self, crc: int, framing: int, unknown: int) -> None:
        """Record the host decoder's own running totals (it keeps them across frames)."""
        with self._lock:
            self._c.crc_errors = crc
            self._c.framing_errors = framing
            self._c.unknown_messages = unknown

    def add_nak(self, code_name: str) -> None:
        with self._lock:
            self._c.naks += 1
            self._c.naks_by_code[code_name] = self._c.naks_by_code.get(code_name, 0) + 1

    def add_rtt(self, rtt_s: float) -> None:
        with self._lock:
            self._rtt_s.append(rtt_s)
            self._rtt_total += 1

    def rtt_samples_s(self) -> np.ndarray:
        """The kept round-trip samples in seconds (oldest first)."""
        with self._lock:
            return np.array(self._rtt_s, dtype=float)

    def clear_rtt(self) -> None:
        """Forget the round-trip samples (e.g. after a warm-up)."""
        with self._lock:
            self._rtt_s.clear()

    def snapshot(self) -> LinkStatsSnapshot:
        with self._lock:
            snap = LinkStatsSnapshot(**{**self._c.__dict__, "naks_by_code": dict(self._c.naks_by_code)})
            rtt = np.array(self._rtt_s, dtype=float)
            snap.rtt_count = self._rtt_total
        if rtt.size:
            snap.rtt_p50_ms = float(np.percentile(rtt, 50) * 1e3)
            snap.rtt_p99_ms = float(np.percentile(rtt, 99) * 1e3)
            snap.rtt_max_ms = float(rtt.max() * 1e3)
        return snap
