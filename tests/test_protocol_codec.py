"""The Python codec: golden frames byte for byte, CRC, COBS, encode validation, FrameDecoder counters."""

from __future__ import annotations

import json

import pytest
from hypothesis import given
from hypothesis import strategies as st

from pentabot import protocol as p
from pentabot.protocol import golden

GOLDEN = json.loads(golden.GOLDEN_PATH.read_text())["frames"]


def test_golden_file_covers_every_message():
    assert {e["id"] for e in GOLDEN} == set(p.MESSAGES)


@pytest.mark.parametrize("entry", GOLDEN, ids=[f"{e['message']}-{e['seq']}" for e in GOLDEN])
def test_golden_frame_decodes_and_reencodes_byte_for_byte(entry):
    frame = bytes.fromhex(entry["hex"])
    dec = p.FrameDecoder()
    [(seq, msg)] = dec.feed(frame)
    assert seq == entry["seq"]
    assert entry["message"] == msg.NAME and entry["id"] == msg.MSG_ID
    fields = {f.name: (list(getattr(msg, f.name)) if f.count > 1 else getattr(msg, f.name)) for f in msg.FIELDS}
    assert fields == entry["fields"]
    assert p.encode(msg, seq) == frame


def test_golden_file_is_what_the_codec_writes():
    assert golden.render() == golden.GOLDEN_PATH.read_text()


def crc16_reference(data: bytes, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE bit by bit, straight from its definition (the oracle of p.crc16)."""
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def cobs_encode_reference(data: bytes) -> bytes:
    """COBS as the paper defines it, byte by byte (the oracle of p.cobs_encode)."""
    out, block = bytearray(), bytearray()
    for b in data:
        if b == 0:
            out += bytes((len(block) + 1,)) + block
            block.clear()
        else:
            block.append(b)
            if len(block) == 254:
                out += b"\xff" + block
                block.clear()
    return bytes(out + bytes((len(block) + 1,)) + block)


def cobs_decode_reference(data: bytes) -> bytes | None:
    """The inverse of cobs_encode_reference; None for a malformed block."""
    out, i, n = bytearray(), 0, len(data)
    while i < n:
        code, end = data[i], i + data[i]
        if code == 0 or end > n or 0 in data[i + 1 : end]:
            return None
        out += data[i + 1 : end]
        i = end
        if code != 255 and i < n:
            out.append(0)
    return bytes(out)


def test_crc_is_ccitt_false():
    assert p.crc16(b"123456789") == 0x29B1 == crc16_reference(b"123456789")


@given(st.binary(max_size=300), st.integers(0, 0xFFFF))
def test_crc_matches_the_bitwise_definition(data, init):
    assert p.crc16(data, init) == crc16_reference(data, init)


@pytest.mark.parametrize("data", [b"", b"\x00", b"\x00\x00", b"\x11\x00\x22", bytes(range(256)) * 2, b"\xff" * 300])
def test_cobs_roundtrip_and_no_zero_bytes(data):
    enc = p.cobs_encode(data)
    assert 0 not in enc
    assert enc == cobs_encode_reference(data)
    assert p.cobs_decode(enc) == data


@given(st.binary(max_size=600))
def test_cobs_matches_the_reference_encoder(data):
    assert p.cobs_encode(data) == cobs_encode_reference(data)


@given(st.binary(max_size=80))
def test_cobs_decoder_accepts_and_refuses_what_the_reference_does(block):
    want = cobs_decode_reference(block)
    if want is None:
        with pytest.raises(p.ProtocolError, match="malformed COBS block"):
            p.cobs_decode(block)
    else:
        assert p.cobs_decode(block) == want


def test_frames_have_delimiter_and_stay_within_64_bytes():
    for entry in GOLDEN:
        frame = bytes.fromhex(entry["hex"])
        assert frame[-1] == 0 and 0 not in frame[:-1]
        assert len(frame) <= p.MAX_FRAME_BYTES


def test_encode_rejects_values_outside_the_wire_type():
    with pytest.raises(p.ProtocolError, match="duties"):
        p.encode(p.SetDuties(duties=(40000, 0, 0, 0, 0)), 0)
    with pytest.raises(p.ProtocolError, match="expected 5"):
        p.encode(p.SetDuties(duties=(1, 2, 3)), 0)
    with pytest.raises(p.ProtocolError, match="seq"):
        p.encode(p.Identify(), 256)


def test_decoder_resyncs_after_garbage_and_counts_it():
    good = p.encode(p.SetDuties(duties=(5, -5, 0, 0, 0)), 3)
    dec = p.FrameDecoder()
    out = dec.feed(b"\x13\x37\x02\x00" + b"\xaa\xbb" + b"\x00" + good)
    assert out == [(3, p.SetDuties(duties=(5, -5, 0, 0, 0)))]
    assert dec.counters.framing_errors == 2
    assert dec.good_frames == 1


def test_decoder_handles_frames_split_across_reads():
    frames = p.encode(p.Identify(), 1) + p.encode(p.ClearFault(), 2)
    dec = p.FrameDecoder()
    got = []
    for b in frames:
        got += dec.feed(bytes([b]))
    assert [(s, type(m)) for s, m in got] == [(1, p.Identify), (2, p.ClearFault)]


def test_overlong_frame_is_dropped_and_counted_without_buffering():
    dec = p.FrameDecoder()
    for _ in range(100):
        assert dec.feed(b"\x11" * 1000) == []
    assert len(dec._buf) < p.MAX_FRAME_BYTES
    assert dec.feed(b"\x00" + p.encode(p.Identify(), 9)) == [(9, p.Identify())]
    assert dec.counters.framing_errors == 1


def test_crc_error_unknown_id_and_bad_length_are_counted_not_returned():
    dec = p.FrameDecoder()
    bad_crc = bytearray(p.encode(p.SetDuties(duties=(1, 2, 3, 4, 5)), 1))
    bad_crc[4] ^= 0x01
    raw = bytes((0x7E, 0)) + b"\x01"
    unknown = p.cobs_encode(raw + p.crc16(raw).to_bytes(2, "little")) + b"\x00"
    raw = bytes((p.SetDuties.MSG_ID, 0)) + b"\x01\x02"
    short = p.cobs_encode(raw + p.crc16(raw).to_bytes(2, "little")) + b"\x00"
    assert dec.feed(bytes(bad_crc) + unknown + short) == []
    c = dec.counters
    assert (c.crc_errors, c.unknown_messages, c.length_errors, c.good_frames) == (1, 1, 1, 0)


def test_no_single_bit_flip_of_a_frame_is_accepted():
    frame = p.encode(p.Telemetry(applied=(2000, -2000, 0, 7, -7), good_frames=99), 200)
    for i in range(len(frame) - 1):
        for bit in range(8):
            bad = bytearray(frame)
            bad[i] ^= 1 << bit
            assert p.FrameDecoder().feed(bytes(bad)) == [], (i, bit)
