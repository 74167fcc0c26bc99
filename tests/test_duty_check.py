"""The host's cross-check of applied duties with a long backlog of unconfirmed frames (a reader
thread that fell behind while the seq numbers wrapped): no false mismatch, real ones still seen."""

from __future__ import annotations

import pytest

from pentabot.host import duty_check
from pentabot.host.duty_check import DutyCrossCheck


def _counts(i: int) -> tuple[int, ...]:
    return (i % 2000, -(i % 1000), 0, 0, 0)


def test_reports_hundreds_of_frames_late_are_matched_to_the_oldest_frame_with_their_seq() -> None:
    c = DutyCrossCheck(5, 2000)
    c.sent(0)  # identify
    c.arm()
    n = 700    # frames in flight before the first ack is read: the seq wraps twice
    for i in range(1, n + 1):
        c.sent(i & 0xFF, _counts(i))
    assert c.in_flight == n + 1
    for i in range(1, n + 1):
        assert c.report(i & 0xFF, _counts(i)) is None, f"frame {i}"
    assert c.in_flight == 0
    assert c.report(n & 0xFF, _counts(n)) is None   # a periodic telemetry repeating the last seq
    c.sent((n + 1) & 0xFF, _counts(n + 1))
    assert "another program" in (c.report((n + 1) & 0xFF, (1999, 1999, 0, 0, 0)) or "")


def test_a_late_report_with_lost_frames_in_between_still_fits() -> None:
    c = DutyCrossCheck(5, 2000)
    c.sent(0)
    c.arm()
    for i in range(1, 301):
        c.sent(i & 0xFF, _counts(i))
    # frames 1..9 lost on the wire: the first ack is for frame 10 (seq 10, not 266)
    assert c.report(10, _counts(10)) is None
    assert c.in_flight == 290
    assert c.report(11, _counts(11)) is None


def test_an_overflowing_record_restarts_instead_of_a_false_mismatch(monkeypatch) -> None:
    monkeypatch.setattr(duty_check, "MAX_PENDING", 50)
    c = DutyCrossCheck(5, 2000)
    c.sent(0)
    c.arm()
    for i in range(1, 81):
        c.sent(i & 0xFF, _counts(i))
    assert c.resyncs == 1
    assert c.report(5, _counts(5)) is None        # from before the restart: not in the record
    assert c.report(60, _counts(60)) is None      # learned
    assert c.report(61, _counts(61)) is None
    assert "another program" in (c.report(62, (7, 7, 7, 0, 0)) or "")


def test_256_unanswered_frames_then_an_answer_to_the_later_frame_with_the_same_seq() -> None:
    """The board dropped the answers to 256 frames (its transmit buffer was full while the host's
    reader did not read): the next answer names a seq that an older unconfirmed frame also has."""
    c = DutyCrossCheck(5, 2000)
    c.sent(0)
    c.arm()
    for i in range(1, 600):
        c.sent(i & 0xFF, _counts(i))
    assert c.report(1, _counts(1)) is None
    assert c.report(2 + 256, _counts(2 + 256)) is None   # seq 2: frame 258, not frame 2
    assert c.report(3, _counts(259)) is None
    # frame 4 is gone: not a duty of 260 or 516. With 599 frames unconfirmed the seq names three
    # frames each, and a board that far behind loses frames (measured with simavr stopped for
    # 0.7 s: the oldest fitting frame was the wrong one and a later report failed), so this is
    # not a mismatch: the record starts over (counted) and the check holds again from there
    assert c.report(4, _counts(4)) is None and c.ambiguous == 1
    c.sent(600 & 0xFF, _counts(600))
    assert c.report(600 & 0xFF, _counts(600)) is None            # the resync: learnt from this report
    c.sent(601 & 0xFF, _counts(601))
    assert "another program" in (c.report(601 & 0xFF, (1999, 1999, 0, 0, 0)) or "")


def test_the_oldest_unconfirmed_frame_ages_until_a_report_confirms_it() -> None:
    c = DutyCrossCheck(5, 2000)
    c.sent(0)
    assert c.oldest_unconfirmed_s() == 0.0          # not armed: nothing is being checked
    c.arm()
    c.sent(1, _counts(1))
    c.sent(2, _counts(2))
    t_first = c._pending[0].t_s
    assert c.oldest_unconfirmed_s(t_first + 0.3) == pytest.approx(0.3)
    assert c.report(2, _counts(2)) is None          # confirms frames 0..2
    assert c.in_flight == 0 and c.oldest_unconfirmed_s() == 0.0


def _replay(path) -> DutyCrossCheck:
    import gzip

    c = DutyCrossCheck(5, 2000)
    with gzip.open(path, "rt") as fh:
        lines = fh.read().splitlines()
    for line in lines:
        f = line.split()
        if not f or f[0].startswith("#"):
            continue
        if f[0] == "a":
            c.arm()
        elif f[0] == "s":
            counts = None if f[2] == "-" else (int(f[2]), int(f[3]), 0, 0, 0)
            c.sent(int(f[1]), counts, zeroes=bool(int(f[4])), duty_limit=None if f[5] == "-" else int(f[5]))
        else:
            c.report(int(f[1]), (int(f[2]), int(f[3]), 0, 0, 0), int(f[4]), None if f[5] == "-" else int(f[5]))
    return c


def test_a_recorded_simavr_stall_is_no_duty_mismatch() -> None:
    """The calls a BoardLink made to its cross-check while the AVR image in simavr was stopped for
    0.7 s at 1 ms (708 frames in flight, frames lost in the catch-up burst: the board counted
    20 receive overruns): the old check ended in "the board applies duty counts [480, ...] after
    frame seq 59, this host commanded [421, ...]: another program is driving the coils"."""
    from pathlib import Path

    c = _replay(Path(__file__).parent / "data" / "simavr_stall_duty_reports.txt.gz")
    assert c.mismatch is None and c.ambiguous >= 1
