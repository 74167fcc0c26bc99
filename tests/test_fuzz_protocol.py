"""Hypothesis fuzzing of the Python FrameDecoder: random and mutated frames never crash it,
never yield a frame that was not sent, and never stop it resyncing at the next valid frame.

A longer run: PENTABOT_FUZZ_EXAMPLES=20000 pytest tests/test_fuzz_protocol.py
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pentabot import protocol as p

SETTINGS = settings(
    max_examples=int(os.environ.get("PENTABOT_FUZZ_EXAMPLES", "300")),
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)

i16 = st.integers(-0x8000, 0x7FFF)
u16 = st.integers(0, 0xFFFF)
u32 = st.integers(0, 0xFFFFFFFF)
seqs = st.integers(0, 255)
messages = st.one_of(
    st.builds(p.SetDuties, duties=st.tuples(i16, i16, i16, i16, i16)),
    st.builds(p.Configure, watchdog_timeout_ms=u16, telemetry_period_ms=u16, duty_limit=u16),
    st.builds(
        p.Telemetry, applied=st.tuples(i16, i16, i16, i16, i16), faults=u16, good_frames=u32, crc_errors=u32,
        last_seq=seqs, uptime_ms=u32, worst_loop_us=u32,
    ),
    st.sampled_from([p.Identify(), p.EmergencyStop(), p.ClearFault(), p.RequestTelemetry()]),
)
MARKER = (p.SetDuties(duties=(11, -22, 33, -44, 55)), 0xA5)


@SETTINGS
@given(st.binary(max_size=400))
def test_random_bytes_then_a_valid_frame(garbage):
    dec = p.FrameDecoder()
    junk = dec.feed(garbage)
    for seq, msg in junk:  # garbage may contain a valid frame by chance: it must re-encode exactly
        assert p.encode(msg, seq)[:-1] in garbage
    out = dec.feed(b"\x00" + p.encode(MARKER[0], MARKER[1]))
    assert out[-1] == (MARKER[1], MARKER[0])


@SETTINGS
@given(st.lists(st.tuples(messages, seqs), min_size=1, max_size=6), st.data())
def test_mutated_stream_yields_only_frames_that_were_sent(frames, data):
    sent = [(seq, msg) for msg, seq in frames]
    stream = bytearray(b"".join(p.encode(msg, seq) for seq, msg in sent))
    for _ in range(data.draw(st.integers(1, 6))):  # flip, insert or delete bytes
        kind = data.draw(st.sampled_from(["flip", "insert", "delete"]))
        i = data.draw(st.integers(0, len(stream) - 1))
        if kind == "flip":
            stream[i] ^= data.draw(st.integers(1, 255))
        elif kind == "insert":
            stream.insert(i, data.draw(st.integers(0, 255)))
        elif len(stream) > 1:
            del stream[i]
    got = p.FrameDecoder().feed(bytes(stream))
    for item in got:
        assert item in sent  # a mutation never produces a frame that differs from a sent one
    assert len(got) <= len(sent)


@SETTINGS
@given(st.lists(st.tuples(messages, seqs), min_size=1, max_size=8), st.lists(st.integers(1, 70), max_size=20))
def test_any_chunking_gives_the_same_frames(frames, cuts):
    stream = b"".join(p.encode(msg, seq) for msg, seq in frames)
    dec = p.FrameDecoder()
    got, i = [], 0
    for n in cuts:
        got += dec.feed(stream[i : i + n])
        i += n
    got += dec.feed(stream[i:])
    assert got == [(seq, msg) for msg, seq in frames]


@SETTINGS
@given(messages, seqs)
def test_every_message_roundtrips(msg, seq):
    frame = p.encode(msg, seq)
    assert len(frame) <= p.MAX_FRAME_BYTES
    assert p.decode_frame(frame[:-1]) == (seq, msg)
