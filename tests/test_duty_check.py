"""The host's cross-check of applied duties with a long backlog of unconfirmed frames (a reader
thread that fell behind while the seq numbers wrapped): no false mismatch, real ones still seen."""

from __future__ import annotations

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
    assert "another program" in (c.report(4, _counts(4)) or "")  # frame 4 is gone: not a duty of 260 or 516
