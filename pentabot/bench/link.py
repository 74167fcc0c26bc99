"""`pentabot bench link`: round trip set_duties -> duties_ack through the firmware emulator
(or, --board simavr, the real AVR image in simavr paced to the wall clock).

For each byte pacing (unpaced, 115200 baud, 1 Mbaud) it starts the board, connects a
BoardLink and times N synchronous round trips (set_duties, then the duties_ack that answers
it, as the caller sees it). Prints p50 / p99 / max in ms, the wire-time floor of the
two frames at that baud, and the ratio against the unpaced run measured in the same call.
"""

from __future__ import annotations

import argparse

from pentabot import cli_args as ca
import time
from typing import TYPE_CHECKING

from pentabot.bench.report import Column, Table, add_json_option, emit

if TYPE_CHECKING:  # numpy is imported where used: --help stays fast
    import numpy as np

DEFAULT_BAUDS = (0, 115200, 1000000)
# Before (README, protocol 1: a 55-byte telemetry answered every set_duties), p50 / p99 ms.
BEFORE_MS = {0: "0.17 / 0.48", 115200: "8.8 / 20", 1000000: "1.1 / 7-13"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--n", type=ca.integer(1, 10**7), default=1000, help="round trips per baud rate (default 1000)")
    parser.add_argument("--quick", action="store_true", help="200 round trips per baud rate")
    parser.add_argument("--bauds", type=ca.PACED_BAUD, nargs="+", default=list(DEFAULT_BAUDS),
                        help="emulator byte pacing to measure; 0 = unpaced (the baseline)")
    parser.add_argument("--warmup", type=ca.integer(0, 10**6), default=20, help="round trips discarded first")
    parser.add_argument("--seed", type=ca.SEED, default=0, help="seed of the duty sequence")
    parser.add_argument("--board", choices=("emulator", "simavr"), default="emulator",
                        help="the firmware emulator (default) or the AVR image in simavr, paced to the wall clock "
                             "(built per baud rate; no unpaced run)")
    add_json_option(parser)


def wire_time_s(baud: int) -> float:
    """Time the set_duties frame plus its duties_ack answer take on the wire (10 bits/byte)."""
    from pentabot import protocol as proto

    n_bytes = len(proto.encode(proto.SetDuties(duties=(2000, -2000, 1, -1, 0)), 1)) + len(
        proto.encode(proto.DutiesAck(applied=(2000, -2000, 1, -1, 0)), 1)
    )
    return 0.0 if baud <= 0 else n_bytes * 10.0 / baud


_BOARD_NAMES = {"emulator": "emulator", "simavr": "AVR image in simavr"}


def _board(kind: str, baud: int):
    """The board process for one row: the emulator, or the AVR image built for `baud` in simavr."""
    if kind == "simavr":
        from pentabot.firmware.avr_stream import elf_for_baud
        from pentabot.firmware.build import make
        from pentabot.firmware.simavr import SimavrProcess

        make("simavr", tools=("make", "avr-g++"))
        make("avr", tools=("make", "avr-g++"), PENTABOT_BAUD=baud)
        return SimavrProcess(elf_for_baud(baud))
    from pentabot.firmware.emulator import EmulatorProcess

    return EmulatorProcess(baud=baud)


def measure(baud: int, n: int, warmup: int = 20, seed: int = 0, board: str = "emulator") -> np.ndarray:
    """N round-trip times in seconds through an emulator paced at `baud` (0 = unpaced), or
    through the AVR image in simavr (board="simavr")."""
    import numpy as np

    from pentabot.host.link import BoardLink

    rng = np.random.default_rng(seed)
    duties = rng.uniform(-1.0, 1.0, size=(n + warmup, 5))
    out = np.empty(n)
    with (
        _board(board, baud) as emu,
        BoardLink(str(emu.port), baud if baud > 0 else 115200, auto_reconnect=False, handshake_timeout_s=20.0) as link,
    ):
        # A bench, not a control loop: a host paused past the 100 ms default (a loaded CI machine) must
        # not latch comm_timeout and end the run, so the watchdog gets its longest setting.
        from pentabot import protocol as proto

        link.configure(watchdog_timeout_ms=proto.MAX_WATCHDOG_TIMEOUT_MS)
        for i in range(n + warmup):
            t0 = time.perf_counter()
            link.set_duties_and_wait(duties[i], timeout_s=1.0)
            dt = time.perf_counter() - t0
            if i >= warmup:
                out[i - warmup] = dt
    return out


def run(args: argparse.Namespace) -> int:
    import numpy as np
    from tqdm import tqdm

    from pentabot.errors import UsageError

    n = 200 if args.quick else args.n
    if n < 10:
        raise UsageError(f"--n must be at least 10 round trips, got {n}")
    bauds = list(dict.fromkeys(args.bauds))
    if any(b < 0 for b in bauds):
        raise UsageError(f"--bauds must be >= 0 (0 = unpaced), got {bauds}")
    if args.board == "simavr":
        bauds = [b for b in bauds if b > 0]  # simavr runs the UART as built: no unpaced row
        if not bauds:
            raise UsageError("--board simavr needs a baud rate above 0 in --bauds (e.g. --bauds 115200 1000000)")
    results: dict[int, np.ndarray] = {}
    for baud in tqdm(bauds, desc="link round trips", unit="baud", leave=False):
        results[baud] = measure(baud, n, args.warmup, args.seed, args.board)

    base = results.get(0)
    base_p50 = float(np.median(base)) if base is not None else None
    table = Table(
        f"round trip set_duties -> duties_ack through the {_BOARD_NAMES[args.board]}, N={n} per row (ms)",
        [Column("pacing", "pacing"), Column("p50_ms", "p50", ".3f"), Column("p99_ms", "p99", ".3f"),
         Column("max_ms", "max", ".3f"), Column("wire_floor_ms", "wire floor", ".3f"),
         Column("p50_over_unpaced", "p50/unpaced", ".2f")],
        notes=["wire floor = bytes of both frames x 10 bits / baud; the rest is pty, board (emulator loop, or "
               "the firmware in simavr, paced: its pty pumped every 50 us simulated) and host threads",
               "before (README, protocol 1: a 55-byte telemetry answered each command), p50 / p99 ms: "
               + "; ".join(f"{'unpaced' if b == 0 else f'{b} Bd'} {v}" for b, v in BEFORE_MS.items())],
    )
    for baud, rtt in results.items():
        ms = rtt * 1e3
        table.add(pacing="unpaced" if baud == 0 else f"{baud} Bd", p50_ms=float(np.percentile(ms, 50)),
                  p99_ms=float(np.percentile(ms, 99)), max_ms=float(ms.max()), wire_floor_ms=wire_time_s(baud) * 1e3,
                  p50_over_unpaced=float(np.median(rtt)) / base_p50 if base_p50 else None)
    emit(args, table, meta={"bench": "link", "n": n, "warmup": args.warmup, "seed": args.seed, "board": args.board})
    return 0
