"""Differential fuzzing: the C++ firmware decoder and the Python host decoder, fed the same
seeded random and mutated byte streams, accept exactly the same frames and count the same errors."""

from __future__ import annotations

import random
import subprocess

from pentabot import protocol as p
from pentabot.protocol.codec import pack_payload


def _streams(n: int, seed: int) -> list[bytes]:
    rng = random.Random(seed)
    msgs = [
        p.SetDuties(duties=(1999, -1999, 0, 1, -1)), p.Identify(), p.ClearFault(),
        p.Configure(watchdog_timeout_ms=100, telemetry_period_ms=0, duty_limit=1000),
        p.Telemetry(applied=(5, -5, 0, 0, 0), good_frames=2**32 - 1), p.Nak(code=2, refers_id=9, refers_seq=1),
    ]
    out = []
    for i in range(n):
        kind = i % 4
        if kind == 0:  # pure garbage, zero-heavy or not
            out.append(bytes(rng.choice((0, rng.randrange(256))) for _ in range(rng.randrange(1, 200))))
            continue
        stream = bytearray(b"".join(p.encode(rng.choice(msgs), rng.randrange(256)) for _ in range(rng.randrange(1, 6))))
        for _ in range(rng.randrange(0 if kind == 1 else 1, 8)):  # kind 1 may stay clean
            op, j = rng.randrange(4), rng.randrange(len(stream))
            if op == 0:
                stream[j] ^= 1 << rng.randrange(8)
            elif op == 1:
                stream.insert(j, rng.randrange(256))
            elif op == 2 and len(stream) > 1:
                del stream[j]
            else:
                stream[j:j] = bytes(rng.randrange(1, 256) for _ in range(rng.randrange(1, 80)))  # may go over-long
        out.append(bytes(stream))
    return out


def test_cpp_and_python_decoders_agree_on_every_stream(build_target):
    dump = build_target("native") / "native" / "frame-dump"
    streams = _streams(3000, seed=2024)
    proc = subprocess.run(
        [str(dump)], input="".join(s.hex() + "\n" for s in streams), capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = proc.stdout.splitlines()
    assert len(lines) == len(streams)
    accepted_somewhere = 0
    for stream, line in zip(streams, lines, strict=True):
        counts, frames = line.split("|")
        good, crc, framing = (int(v) for v in counts.split())
        cpp = []
        for item in frames.split():
            mid, seq, payload = item.split(":")
            cls = p.MESSAGES.get(int(mid, 16))
            if cls is not None and len(payload) // 2 == cls.FORMAT.size:  # the host-level filter
                cpp.append((int(seq, 16), cls.MSG_ID, payload))
        dec = p.FrameDecoder()
        py = [(seq, m.MSG_ID, pack_payload(m).hex()) for seq, m in dec.feed(stream)]
        assert cpp == py, stream.hex()
        c = dec.counters
        assert (good, crc, framing) == (
            c.good_frames + c.unknown_messages + c.length_errors,
            c.crc_errors,
            c.framing_errors,
        ), stream.hex()
        accepted_somewhere += bool(py)
    assert accepted_somewhere > 500  # the streams exercised acceptance, not only rejection

