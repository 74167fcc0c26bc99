"""The host's cross-check of what the board applied against what this host commanded.

The board reports, in every telemetry frame (or duty ack), the duty it applies now in PWM
counts and `last_seq`, the sequence number of the last good frame it received. This host
numbers its own frames, so it knows which commands the board should have seen and what each
one leaves applied. A report that does not fit means someone else is driving the coils:

- last_seq names no frame this host sent since the last report (another writer on the
  port, or an old frame replayed);
- the applied duty is none of the duties this host's frames since the last report could
  have left (another writer whose seq happens to match, a replay, a corrupted state);
- the board's uptime went backwards (it reset under us: its state is not ours any more).

Frames lost on the wire are tolerated: any duty commanded since the last confirmed report
is accepted. A latched fault (applied all zero) is the fault path's business, not this one's.

`DutyCrossCheck` is fed by the link: `sent()` under the write lock before each frame goes
out, `report()` from the reader for each telemetry (or ack carrying the applied duties). The
first mismatch is kept in `.mismatch` (a sentence) until `reset()` (a new handshake).
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

WINDOW = 64  # frames remembered; far fewer than the 256 seq numbers, so a seq is unambiguous


@dataclass(frozen=True)
class _Sent:
    index: int                       # this host's running frame count
    seq: int
    counts: tuple[int, ...] | None   # set_duties: the commanded counts; None: leaves duties as they are
    zeroes: bool = False             # emergency_stop / clear_fault: every coil off
    duty_limit: int | None = None    # configure: the new limit (applied duties are clamped to it)


class DutyCrossCheck:
    """See the module docstring. Thread-safe: the writer and the reader thread both call it."""

    def __init__(self, channels: int, duty_limit: int) -> None:
        self._lock = threading.Lock()
        self.channels = int(channels)
        self._sent: deque[_Sent] = deque(maxlen=WINDOW)
        self._index = 0
        self.reset(duty_limit)

    def reset(self, duty_limit: int | None = None, channels: int | None = None) -> None:
        """Forget everything (a new handshake): the next reports are checked from here on."""
        with self._lock:
            if duty_limit is not None:
                self._limit = int(duty_limit)
            if channels is not None:
                self.channels = int(channels)
            self._sent.clear()
            self._confirmed_index = self._index  # frames before this are not ours to check
            self._applied: tuple[int, ...] = (0,) * self.channels
            self._known = False                  # _applied is not known until the first report
            self._uptime_ms: int | None = None
            self.mismatch: str | None = None
            self.armed = False

    def set_board(self, channels: int, duty_limit: int) -> None:
        """The board's channel count and duty limit (from its identify reply), keeping the record."""
        with self._lock:
            self.channels, self._limit = int(channels), int(duty_limit)
            self._applied = (0,) * self.channels

    def arm(self) -> None:
        """Start checking (after the handshake: reports before it are the last session's)."""
        with self._lock:
            self.armed = True

    def sent(self, seq: int, counts: Sequence[int] | None = None, *, zeroes: bool = False,
             duty_limit: int | None = None) -> None:
        """Record one frame this host is about to write (call before the write)."""
        with self._lock:
            self._index += 1
            c = None if counts is None else tuple(int(x) for x in counts)
            self._sent.append(_Sent(self._index, int(seq) & 0xFF, c, zeroes, duty_limit))

    def _clamp(self, counts: tuple[int, ...], limit: int) -> tuple[int, ...]:
        return tuple(max(-limit, min(limit, c)) for c in counts)

    def report(self, last_seq: int, applied: Sequence[int], faults: int = 0,
               uptime_ms: int | None = None) -> str | None:
        """Check one report from the board; returns the mismatch sentence (also kept) or None."""
        with self._lock:
            if not self.armed or self.mismatch is not None:
                return self.mismatch
            applied_t = tuple(int(x) for x in applied)
            if uptime_ms is not None:
                if self._uptime_ms is not None and uptime_ms + 1 < self._uptime_ms:
                    self.mismatch = (f"the board reset during the run (uptime went from {self._uptime_ms} ms to "
                                     f"{uptime_ms} ms): its state is not what this host commanded")
                    return self.mismatch
                self._uptime_ms = uptime_ms
            frames = [s for s in self._sent if s.index > self._confirmed_index]
            at = None
            for j in range(len(frames) - 1, -1, -1):
                if frames[j].seq == (int(last_seq) & 0xFF):
                    at = j
                    break
            if at is None:
                confirmed = [s for s in self._sent if s.index == self._confirmed_index]
                if confirmed and confirmed[0].seq == (int(last_seq) & 0xFF):
                    frames, at = [], -1  # a periodic report: nothing new since the last one
                elif not self._sent and self._confirmed_index == self._index:
                    return None  # nothing sent since the handshake: nothing to compare with
                else:
                    self.mismatch = (f"the board processed a frame this host did not send (its last seq {last_seq} "
                                     "is none of this host's recent frames): another program is writing to the "
                                     "port, or old frames were replayed")
                    return self.mismatch
            # every duty the board may apply now: the confirmed one, or one left by any of our
            # frames since (frames can be lost on the wire), clamped to the limit in effect
            limit = self._limit
            state = self._applied if self._known else None
            candidates = set() if state is None else {self._clamp(state, limit)}
            for s in frames[: at + 1]:
                if s.duty_limit is not None:
                    limit = s.duty_limit
                    candidates = {self._clamp(c, limit) for c in candidates}
                    if state is not None:
                        state = self._clamp(state, limit)
                if s.zeroes:
                    state = (0,) * self.channels
                    candidates.add(state)
                if s.counts is not None:
                    state = self._clamp(s.counts, limit)
                    candidates.add(state)
            if faults:
                candidates.add((0,) * self.channels)  # a latched fault switches every coil off
            if state is None and not candidates:
                candidates = {applied_t}  # only non-duty frames so far: learn the board's state
            if applied_t not in candidates:
                sent = state if state is not None else "nothing"
                self.mismatch = (f"the board applies duty counts {list(applied_t)} after frame seq {last_seq}, "
                                 f"this host commanded {list(sent) if state is not None else sent}: another "
                                 "program is driving the coils, or frames were replayed")
                return self.mismatch
            if at >= 0:
                self._confirmed_index = frames[at].index
            self._limit = limit
            self._applied, self._known = applied_t, True
            return None
