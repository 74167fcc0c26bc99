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

A reader thread that falls behind (its reports arrive hundreds of frames late, after the seq
numbers have wrapped) is not a mismatch: a report names the oldest unconfirmed frame with its
seq, which is the one the board processed, since the board answers in order.

A board that falls behind is another matter: with more than 256 frames unconfirmed the seq
names several of them, and a board that is that far behind also loses frames (a simulator
catching up feeds the queued bytes at wire speed and its receive buffer overruns), so "the
oldest frame with that seq whose duties fit" can be the wrong one (duties near a hold repeat)
and a later report then fails for no fault of anyone's (measured: simavr stopped for 0.7 s at
1 ms gave "the board applies duty counts ... another program is driving the coils"). Reports
that do not fit after such an ambiguous one restart the record (as an overflow does, counted
in `ambiguous`) instead of raising a mismatch; the age of the oldest unconfirmed frame
(`oldest_unconfirmed_s`) is what tells the loop that the board is behind (its link_stall
stop), long before that.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

# Frames sent and not yet confirmed by a report, at most: far more than a healthy link ever has in
# flight (a few), so a long backlog (a board or a reader thread that fell behind) is still checked.
# Past it the record restarts from the next report (counted in `resyncs`), never a false mismatch.
MAX_PENDING = 4096
# A mismatch with at least this many frames unconfirmed names the backlog in its message.
BACKLOG_NOTE_FRAMES = 32


SEQ_VALUES = 256   # an 8-bit seq: more frames in flight than this and it names several

@dataclass(frozen=True)
class _Sent:
    index: int                       # this host's running frame count
    seq: int
    t_s: float                       # time.monotonic() when it was sent
    counts: tuple[int, ...] | None   # set_duties: the commanded counts; None: leaves duties as they are
    zeroes: bool = False             # emergency_stop / clear_fault: every coil off
    duty_limit: int | None = None    # configure: the new limit (applied duties are clamped to it)


class DutyCrossCheck:
    """See the module docstring. Thread-safe: the writer and the reader thread both call it.

    Reports come in the order the board processed the frames, so a report's seq names the
    OLDEST unconfirmed frame with that seq: with more than 256 frames in flight (a reader that
    fell behind) a seq appears twice in the record, and only the oldest is the one the board
    means. Frames a report confirms leave the record; the last one is kept for the periodic
    telemetry that repeats its seq.
    """

    def __init__(self, channels: int, duty_limit: int) -> None:
        self._lock = threading.Lock()
        self.channels = int(channels)
        self._pending: deque[_Sent] = deque()
        self._index = 0
        self.resyncs = 0
        self.ambiguous = 0   # reports not checked: their seq named several unconfirmed frames
        self.reset(duty_limit)

    def reset(self, duty_limit: int | None = None, channels: int | None = None) -> None:
        """Forget everything (a new handshake): the next reports are checked from here on."""
        with self._lock:
            if duty_limit is not None:
                self._limit = int(duty_limit)
            if channels is not None:
                self.channels = int(channels)
            self._pending.clear()
            self._confirmed: _Sent | None = None
            self._applied: tuple[int, ...] = (0,) * self.channels
            self._known = False                  # _applied is not known until the first report
            self._resync = False                 # the record overflowed: learn from the next report
            self._uptime_ms: int | None = None
            self._uncertain = False              # a report's seq named several frames since the last resync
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
            c = None if counts is None else tuple(map(int, counts))
            if len(self._pending) >= MAX_PENDING:
                # nothing confirmed for thousands of frames: start over at the next report
                self._pending.clear()
                self._confirmed, self._known, self._resync = None, False, True
                self.resyncs += 1
            self._pending.append(_Sent(self._index, int(seq) & 0xFF, time.monotonic(), c, zeroes, duty_limit))

    @property
    def in_flight(self) -> int:
        """Frames sent that no report has confirmed yet."""
        return len(self._pending)

    def oldest_unconfirmed_s(self, now_s: float | None = None) -> float:
        """How long ago the oldest frame no report has confirmed was sent, s (0 when none): on a
        healthy link about one round trip; a board that stopped answering or fell behind lets
        it grow (the control loop's link_stall stop)."""
        with self._lock:
            if not self.armed or not self._pending:
                return 0.0
            oldest = self._pending[0].t_s
        return (time.monotonic() if now_s is None else now_s) - oldest

    def _clamp(self, counts: tuple[int, ...], limit: int) -> tuple[int, ...]:
        # the common case (several times per report, every cycle): nothing beyond the limit
        if -limit <= min(counts) and max(counts) <= limit:
            return counts
        return tuple([max(-limit, min(limit, c)) for c in counts])

    def report(self, last_seq: int, applied: Sequence[int], faults: int = 0,
               uptime_ms: int | None = None) -> str | None:
        """Check one report from the board; returns the mismatch sentence (also kept) or None."""
        with self._lock:
            if not self.armed or self.mismatch is not None:
                return self.mismatch
            applied_t = tuple(map(int, applied))
            if uptime_ms is not None:
                if self._uptime_ms is not None and uptime_ms + 1 < self._uptime_ms:
                    self.mismatch = (f"the board reset during the run (uptime went from {self._uptime_ms} ms to "
                                     f"{uptime_ms} ms): its state is not what this host commanded")
                    return self.mismatch
                self._uptime_ms = uptime_ms
            seq = int(last_seq) & 0xFF
            pending = self._pending
            if len(pending) > SEQ_VALUES and not self._uncertain:
                # the seq names several frames: the oldest that fits is taken, as for a reader
                # that fell behind, but with frames lost it can be the wrong one
                self._uncertain = True
            if self._resync:
                at = next((j for j, s in enumerate(pending) if s.seq == seq), None)
                if at is None:
                    return None   # a frame from before the overflow: wait for one in the record
                self._confirm(at, applied_t, self._limit)
                self._resync = False
                self._uncertain = len(pending) > SEQ_VALUES
                return None
            zero = (0,) * self.channels
            # Walk the unconfirmed frames oldest first, keeping every duty the board may apply
            # after each: the confirmed one, or one left by any of our frames since (frames can
            # be lost on the wire), clamped to the limit in effect. The report names the first
            # frame with its seq whose duties fit; a later one with the same seq only when the
            # 256 frames between were all lost or unanswered (a reader that fell far behind).
            limit = self._limit
            state = self._applied if self._known else None
            candidates = set() if state is None else {self._clamp(state, limit)}
            first_state: tuple[int, ...] | None = None
            seen = False
            for j, s in enumerate(pending):
                if s.duty_limit is not None:
                    limit = s.duty_limit
                    candidates = {self._clamp(c, limit) for c in candidates}
                    if state is not None:
                        state = self._clamp(state, limit)
                if s.zeroes:
                    state = zero
                    candidates.add(state)
                if s.counts is not None:
                    state = self._clamp(s.counts, limit)
                    candidates.add(state)
                if s.seq != seq:
                    continue
                if not seen:
                    seen, first_state = True, state
                if self._fits(applied_t, candidates, state, faults):
                    self._confirm(j, applied_t, limit)
                    return None
            if self._uncertain:
                # no fit after an ambiguous report: the record may have been matched to the wrong
                # frames (a board far behind that lost some), so start over, not a mismatch
                self.ambiguous += 1
                self._pending.clear()
                self._confirmed, self._known, self._resync = None, False, True
                return None
            if not seen:
                if self._confirmed is not None and self._confirmed.seq == seq:
                    # a periodic report: nothing new since the last one
                    limit, state = self._limit, self._applied if self._known else None
                    if self._fits(applied_t, set() if state is None else {self._clamp(state, limit)}, state, faults):
                        self._confirm(-1, applied_t, limit)
                        return None
                    first_state = state
                elif self._confirmed is None and not pending:
                    return None  # nothing sent since the handshake: nothing to compare with
                else:
                    self.mismatch = (f"the board processed a frame this host did not send (its last seq {last_seq} "
                                     "is none of this host's recent frames): another program is writing to the "
                                     "port, or old frames were replayed" + self._backlog())
                    return self.mismatch
            self.mismatch = (f"the board applies duty counts {list(applied_t)} after frame seq {last_seq}, "
                             f"this host commanded {list(first_state) if first_state is not None else 'nothing'}: "
                             "another program is driving the coils, or frames were replayed" + self._backlog())
            return self.mismatch

    def _backlog(self) -> str:
        """A mismatch's last words when many frames were unconfirmed: a board (or a reader) that
        far behind is the likelier story than another writer, and the message says so."""
        n = len(self._pending)
        if n < BACKLOG_NOTE_FRAMES:
            return ""
        return (f" ({n} frames sent were not confirmed yet: the board or this host's reader was that far behind, "
                "e.g. a simulated board slower than the wall clock)")

    def _fits(self, applied: tuple[int, ...], candidates: set[tuple[int, ...]], state: tuple[int, ...] | None,
              faults: int) -> bool:
        """Whether `applied` is a duty the board may apply (a latched fault: all off too)."""
        if applied in candidates:
            return True
        if faults and applied == (0,) * self.channels:
            return True   # a latched fault switches every coil off
        return state is None and not candidates   # only non-duty frames so far: learn the board's state

    def _confirm(self, at: int, applied: tuple[int, ...], limit: int) -> None:
        """Frames pending[0..at] are confirmed (drop them); the board applies `applied` under `limit`."""
        for _ in range(at + 1):
            self._confirmed = self._pending.popleft()
        self._limit = limit
        self._applied, self._known = applied, True
        if not self._pending:
            self._uncertain = False   # the board confirmed the newest frame sent: nothing left to mistake
