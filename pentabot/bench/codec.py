"""`pentabot bench codec`: encode and decode time per frame, Python codec and the C++ firmware codec.

Medians over repeats, in microseconds per frame, for set_duties (host -> board, 16 bytes),
its duties_ack answer (18 bytes) and telemetry (board -> host, 59 bytes); the C++ figures come
from build/native/bench-codec.
"""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the codec benchmark."""
    parser.add_argument(
        "--iterations", type=int, default=5000, help="frames per timed repeat (Python; C++ runs 40x more)"
    )
    parser.add_argument("--repeats", type=int, default=7, help="timed repeats; the median is reported")
    parser.add_argument("--no-cpp", action="store_true", help="skip the C++ codec (no build)")


def python_codec_us(iterations: int, repeats: int) -> dict[str, dict[str, float]]:
    """Median µs per frame to encode and to decode (FrameDecoder.feed) each benchmark message."""
    import statistics
    import time

    from pentabot.protocol import DutiesAck, FrameDecoder, SetDuties, Telemetry, encode

    messages = {
        "set_duties": SetDuties(duties=(2000, -2000, 0, 1, -1)),
        "duties_ack": DutiesAck(acked_seq=7, clamped_mask=0, applied=(-800, -400, 0, 400, 800)),
        "telemetry": Telemetry(applied=(-600, -300, 0, 300, 600), good_frames=123456, uptime_ms=987654),
    }
    out: dict[str, dict[str, float]] = {}
    for name, msg in messages.items():
        enc_t, dec_t = [], []
        frame = encode(msg, 0)
        stream = frame * iterations
        for _ in range(repeats):
            t0 = time.perf_counter()
            for i in range(iterations):
                encode(msg, i & 0xFF)
            enc_t.append((time.perf_counter() - t0) / iterations * 1e6)
            dec = FrameDecoder()
            t0 = time.perf_counter()
            for _ in range(iterations):  # one feed per frame, as a serial read loop would
                dec.feed(frame)
            dec_t.append((time.perf_counter() - t0) / iterations * 1e6)
            if dec.good_frames != iterations:
                raise RuntimeError("decoder lost frames during the benchmark")
        dec = FrameDecoder()
        t0 = time.perf_counter()
        got = dec.feed(stream)  # the whole stream in one call: per-frame cost without call overhead
        bulk = (time.perf_counter() - t0) / iterations * 1e6
        assert len(got) == iterations
        out[name] = {
            "frame_bytes": len(frame),
            "encode_us": statistics.median(enc_t),
            "decode_us": statistics.median(dec_t),
            "decode_bulk_us": bulk,
        }
    return out


def cpp_codec_us(iterations: int, repeats: int) -> dict[str, dict[str, float]]:
    """Median µs per frame of the firmware's C++ codec (native build, -O2)."""
    import json
    import subprocess

    from pentabot.firmware.build import native_binary

    binary = native_binary("bench-codec")
    res = subprocess.run([str(binary), str(iterations), str(repeats)], capture_output=True, text=True, check=True)
    data = json.loads(res.stdout)
    return {
        k: {"frame_bytes": v["frame_bytes"], "encode_us": v["encode_ns"] / 1000, "decode_us": v["decode_ns"] / 1000}
        for k, v in data.items()
    }


def run(args: argparse.Namespace) -> int:
    """Print the table of figures."""
    from pentabot.errors import UsageError

    if args.iterations < 1 or args.repeats < 1:
        raise UsageError("--iterations and --repeats must be >= 1")
    py = python_codec_us(args.iterations, args.repeats)
    cpp = None if args.no_cpp else cpp_codec_us(args.iterations * 40, args.repeats)
    print(f"codec, median of {args.repeats} repeats, µs per frame")
    print(
        f"{'message':<12}{'bytes':>6}{'py encode':>11}{'py decode':>11}{'py bulk':>9}"
        f"{'C++ enc':>9}{'C++ dec':>9}{'py/C++ dec':>12}"
    )
    for name, p in py.items():
        line = (
            f"{name:<12}{p['frame_bytes']:>6}{p['encode_us']:>11.2f}{p['decode_us']:>11.2f}{p['decode_bulk_us']:>9.2f}"
        )
        if cpp is not None:
            c = cpp[name]
            line += f"{c['encode_us']:>9.3f}{c['decode_us']:>9.3f}{p['decode_us'] / c['decode_us']:>11.0f}x"
        print(line)
    return 0
