"""Python framing of the protocol: CRC-16/CCITT-FALSE, COBS, encode(msg, seq) and FrameDecoder.

A frame on the wire is COBS([msg_id][seq][payload][crc16 LE]) + b"\\x00" (see spec.yaml,
`framing`). The decoder resynchronizes at every 0x00, so garbage costs at most the frame
it hits; a frame is only returned when its CRC, length and message id all check out.
"""

from __future__ import annotations

import binascii
import struct
from dataclasses import dataclass, fields

from cobs import cobs as _cobs  # C implementation; tests/test_protocol_codec.py holds a pure-Python oracle

from pentabot.protocol.generated import (
    CRC_INIT,
    CRC_POLY,
    HEADER_BYTES,
    MAX_FRAME_BYTES,
    MAX_RAW_BYTES,
    MESSAGES,
    Message,
)

_RANGES = {
    "B": (0, 0xFF),
    "b": (-0x80, 0x7F),
    "H": (0, 0xFFFF),
    "h": (-0x8000, 0x7FFF),
    "I": (0, 0xFFFFFFFF),
    "i": (-0x80000000, 0x7FFFFFFF),
}
_TYPE_CODE = {"u8": "B", "i8": "b", "u16": "H", "i16": "h", "u32": "I", "i32": "i"}


class ProtocolError(ValueError):
    """A message cannot be encoded (bad field value) or a frame cannot be decoded."""


if CRC_POLY != 0x1021:  # binascii.crc_hqx computes exactly this polynomial, unreflected
    raise ImportError(f"spec.yaml's CRC polynomial 0x{CRC_POLY:04x} is not CRC-16/CCITT's 0x1021: update crc16()")


def crc16(data: bytes, crc: int = CRC_INIT) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no xorout), in C (binascii)."""
    return binascii.crc_hqx(data, crc)


def cobs_encode(data: bytes) -> bytes:
    """COBS-encode `data` (no delimiter added); the result contains no 0x00."""
    return _cobs.encode(data)


def cobs_decode(data: bytes) -> bytes:
    """Decode one COBS block (no delimiter); raises ProtocolError on a malformed block."""
    try:
        return _cobs.decode(data)
    except _cobs.DecodeError as exc:
        raise ProtocolError(f"malformed COBS block: {exc}") from None


def pack_payload(msg: Message) -> bytes:
    """The message's payload bytes; ProtocolError names a field outside its wire type."""
    flat: list[int] = []
    try:
        for info in msg.FIELDS:
            value = getattr(msg, info.name)
            if info.count > 1:
                if len(value) != info.count:
                    raise ValueError
                flat.extend(value)
            else:
                flat.append(value)
        if bool not in map(type, flat):   # any(isinstance(v, bool)), bool has no subclasses
            return msg.FORMAT.pack(*flat)
    except (struct.error, TypeError, ValueError):
        pass
    return _pack_checked(msg)  # slow path: find the bad field and name it


def _pack_checked(msg: Message) -> bytes:
    values: list[int] = []
    for info in msg.FIELDS:
        value = getattr(msg, info.name)
        items = list(value) if info.count > 1 else [value]
        if len(items) != info.count:
            raise ProtocolError(f"{msg.NAME}.{info.name}: expected {info.count} values, got {len(items)}")
        lo, hi = _RANGES[_TYPE_CODE[info.type]]
        for v in items:
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise ProtocolError(f"{msg.NAME}.{info.name}: {v!r} is not a {info.type} ({lo}..{hi})")
        values.extend(int(v) for v in items)
    return msg.FORMAT.pack(*values)


def unpack_payload(cls: type[Message], payload: bytes) -> Message:
    """Build a message of class `cls` from its payload bytes (length must match)."""
    if len(payload) != cls.FORMAT.size:
        raise ProtocolError(f"{cls.NAME}: payload is {len(payload)} bytes, expected {cls.FORMAT.size}")
    flat = cls.FORMAT.unpack(payload)
    kwargs: dict[str, object] = {}
    i = 0
    for info in cls.FIELDS:
        if info.count > 1:
            kwargs[info.name] = tuple(flat[i : i + info.count])
        else:
            kwargs[info.name] = flat[i]
        i += info.count
    return cls(**kwargs)


def encode(msg: Message, seq: int) -> bytes:
    """A complete frame for `msg` with sequence number `seq` (0..255), delimiter included."""
    if not 0 <= seq <= 0xFF:
        raise ProtocolError(f"seq {seq} is not a u8")
    raw = bytes((msg.MSG_ID, seq)) + pack_payload(msg)
    raw += struct.pack("<H", crc16(raw))
    frame = cobs_encode(raw) + b"\x00"
    if len(frame) > MAX_FRAME_BYTES:  # the generator guarantees this; keep the check cheap
        raise ProtocolError(f"{msg.NAME}: frame of {len(frame)} bytes exceeds {MAX_FRAME_BYTES}")
    return frame


def decode_frame(block: bytes) -> tuple[int, Message]:
    """Decode one frame without its delimiter into (seq, message); ProtocolError if invalid."""
    raw = cobs_decode(block)
    if len(raw) < HEADER_BYTES + 2:
        raise ProtocolError(f"frame of {len(raw)} bytes is too short")
    body, crc = raw[:-2], struct.unpack("<H", raw[-2:])[0]
    if crc16(body) != crc:
        raise ProtocolError("CRC mismatch")
    cls = MESSAGES.get(body[0])
    if cls is None:
        raise ProtocolError(f"unknown message id 0x{body[0]:02X}")
    return body[1], unpack_payload(cls, body[HEADER_BYTES:])


@dataclass
class DecoderCounters:
    """What a FrameDecoder has seen; every dropped frame is counted in exactly one field."""

    good_frames: int = 0
    crc_errors: int = 0
    framing_errors: int = 0  # bad COBS, too short, or over-long (dropped up to the next 0x00)
    unknown_messages: int = 0  # valid CRC but unknown id
    length_errors: int = 0  # valid CRC, known id, wrong payload length

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


class FrameDecoder:
    """Incremental decoder: feed() any chunk of bytes, get back the complete valid frames.

    Bytes are buffered up to the next 0x00; a frame longer than the protocol allows is
    dropped (counted) without buffering it, so memory stays bounded on any input.
    """

    def __init__(self) -> None:
        self.counters = DecoderCounters()
        self._buf = bytearray()
        self._overlong = False
        self.last_error = ""  # what was wrong with the last frame dropped (for error messages)

    @property
    def good_frames(self) -> int:
        return self.counters.good_frames

    @property
    def crc_errors(self) -> int:
        return self.counters.crc_errors

    @property
    def framing_errors(self) -> int:
        return self.counters.framing_errors

    def reset(self) -> None:
        """Drop any partial frame (e.g. after reopening the port); counters are kept."""
        self._buf.clear()
        self._overlong = False

    def feed(self, data: bytes) -> list[tuple[int, Message]]:
        """Consume bytes; return (seq, message) for every valid frame completed by them."""
        out: list[tuple[int, Message]] = []
        start = 0
        limit = MAX_FRAME_BYTES - 1
        while True:
            end = data.find(0, start)
            chunk = data[start:] if end < 0 else data[start:end]
            if not self._overlong:
                if len(self._buf) + len(chunk) > limit:
                    self._overlong = True
                    self._buf.clear()
                else:
                    self._buf += chunk
            if end < 0:
                return out
            self._finish(out)
            start = end + 1

    def _finish(self, out: list[tuple[int, Message]]) -> None:
        c = self.counters
        if self._overlong:
            c.framing_errors += 1
        elif self._buf:
            block = bytes(self._buf)
            try:
                raw = cobs_decode(block)
            except ProtocolError:
                c.framing_errors += 1
            else:
                self._classify(raw, out)
        self._buf.clear()
        self._overlong = False

    def _classify(self, raw: bytes, out: list[tuple[int, Message]]) -> None:
        c = self.counters
        if len(raw) < HEADER_BYTES + 2 or len(raw) > MAX_RAW_BYTES:
            c.framing_errors += 1
            return
        body, crc = raw[:-2], raw[-2] | (raw[-1] << 8)
        if crc16(body) != crc:
            c.crc_errors += 1
            self.last_error = f"CRC mismatch (the frame carries 0x{crc:04x}, this host computes 0x{crc16(body):04x})"
            return
        cls = MESSAGES.get(body[0])
        if cls is None:
            c.unknown_messages += 1
            self.last_error = f"unknown message id 0x{body[0]:02x}"
            return
        payload = body[HEADER_BYTES:]
        if len(payload) != cls.FORMAT.size:
            c.length_errors += 1
            self.last_error = (f"{cls.NAME} with {len(payload)} payload bytes where this host's spec has "
                               f"{cls.FORMAT.size}")
            return
        c.good_frames += 1
        out.append((body[1], unpack_payload(cls, payload)))
