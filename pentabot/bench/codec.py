"""`pentabot bench codec`: encode and decode time per frame, Python codec and the C++ firmware codec.

Medians over repeats, in microseconds per frame, for set_duties (host -> board, 16 bytes),
its duties_ack answer (18 bytes) and telemetry (board -> host, 59 bytes); the C++ figures come
from build/native/bench-codec.
"""

from __future__ import annotations

import argparse

from pentabot.bench.report import Column, Table, add_json_option, emit, median_per_call_s
from pentabot import cli_args as ca


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the codec benchmark."""
    parser.add_argument("--iterations", type=ca.integer(1, 10**7), default=5000,
                        help="frames per timed repeat (Python; C++ runs 40x more)")
    parser.add_argument("--repeats", type=ca.integer(1, 1000), default=7, help="timed repeats; the median is reported")
    parser.add_argument("--no-cpp", action="store_true", help="skip the C++ codec (no build)")
    add_json_option(parser)


def python_codec_us(iterations: int, repeats: int) -> dict[str, dict[str, float]]:
    """Median µs per frame to encode and to decode (FrameDecoder.feed) each benchmark message."""
    import time

    from pentabot.protocol import DutiesAck, FrameDecoder, SetDuties, Telemetry, encode

    messages = {
        "set_duties": SetDuties(duties=(2000, -2000, 0, 1, -1)),
        "duties_ack": DutiesAck(acked_seq=7, clamped_mask=0, applied=(-800, -400, 0, 400, 800)),
        "telemetry": Telemetry(applied=(-600, -300, 0, 300, 600), good_frames=123456, uptime_ms=987654),
    }
    out: dict[str, dict[str, float]] = {}
    for name, msg in messages.items():
        frame = encode(msg, 0)
        stream = frame * iterations
        enc_s = median_per_call_s(lambda msg=msg: encode(msg, 7), iterations, repeats)
        dec = FrameDecoder()
        dec_s = median_per_call_s(lambda dec=dec, frame=frame: dec.feed(frame), iterations, repeats)  # a read loop
        if dec.good_frames != iterations * repeats:
            raise RuntimeError("decoder lost frames during the benchmark")
        dec = FrameDecoder()
        t0 = time.perf_counter()
        got = dec.feed(stream)  # the whole stream in one call: per-frame cost without call overhead
        bulk = (time.perf_counter() - t0) / iterations * 1e6
        assert len(got) == iterations
        out[name] = {
            "frame_bytes": len(frame),
            "encode_us": enc_s * 1e6,
            "decode_us": dec_s * 1e6,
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
    table = Table(
        f"codec, median of {args.repeats} repeats, µs per frame",
        [Column("message", "message"), Column("frame_bytes", "bytes"), Column("py_encode_us", "py encode", ".2f"),
         Column("py_decode_us", "py decode", ".2f"), Column("py_bulk_us", "py bulk", ".2f"),
         Column("cpp_encode_us", "C++ enc", ".3f"), Column("cpp_decode_us", "C++ dec", ".3f"),
         Column("py_over_cpp_decode", "py/C++ dec", ".0f")],
    )
    for name, p in py.items():
        c = cpp[name] if cpp is not None else None
        table.add(message=name, frame_bytes=p["frame_bytes"], py_encode_us=p["encode_us"],
                  py_decode_us=p["decode_us"], py_bulk_us=p["decode_bulk_us"],
                  cpp_encode_us=c and c["encode_us"], cpp_decode_us=c and c["decode_us"],
                  py_over_cpp_decode=c and p["decode_us"] / c["decode_us"])
    emit(args, table, meta={"bench": "codec", "iterations": args.iterations, "repeats": args.repeats})
    return 0
