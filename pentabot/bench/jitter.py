"""`pentabot bench jitter`: how late this machine wakes a periodic loop (a cyclictest in Python).

Before blaming the control loop for a missed deadline, measure what the machine allows: a loop
that does nothing but sleep until its next period (absolute deadlines, as the control loop
does) and records how late each wake-up came. With `--realtime` it asks for what
`pentabot run --realtime` asks for (SCHED_FIFO, one CPU, locked memory) and says what it got,
so the figure is the floor under every `pentabot hil` and `bench latency` result on this
machine: a loop cannot hold a 1 ms deadline where its bare wake-ups are 2 ms late.
A virtual machine's hypervisor or a power-saving CPU shows up here as a long tail.

Then the stall measurement, the floor independent of sleeping: a loop that spins on the clock
and notes every gap between two readings longer than 100 µs (the CPU was taken from it: another
task, an interrupt, the hypervisor). It sleeps SPIN_SLEEP_FRACTION of each period (its lateness
beyond that counted as a stall too): a SCHED_FIFO task that never sleeps is stopped by the
kernel for 50 ms every second (sched_rt_runtime_us, 95 % of a CPU), which would be measured
instead. Printed: gaps > 100 µs and > 1 ms per second, the longest, and the fraction of
--period-ms deadlines the machine alone would make a loop miss: one whose cycle needs no CPU
time (a period wholly stalled) and one that needs half a period (`--work-us`, default half).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from pentabot import cli_args as ca
from pentabot.bench.report import Column, Table, add_json_option, emit
from pentabot.sil.steal_monitor import read_steal_s, steal_note, steal_taken_s


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--period-ms", type=ca.number(0.05, 1000.0, unit="ms"), default=1.0,
                   help="loop period, ms (default 1: the fast HIL's period)")
    p.add_argument("--duration-s", type=ca.number(0.01, 3600.0, unit="s"), default=30.0,
                   help="length of the measurement (default 30 s)")
    p.add_argument("--realtime", action="store_true",
                   help="as `run --realtime`: SCHED_FIFO, one CPU, locked memory where permitted (printed)")
    p.add_argument("--spin-s", type=ca.number(0.0, 3600.0, unit="s"), default=10.0,
                   help="length of the stall measurement (spinning loop) after the wake-ups (default 10 s; 0: none)")
    p.add_argument("--work-us", type=ca.number(0.0, 1e6, unit="us"), default=None,
                   help="CPU time a cycle needs, for the missed-deadline floor (default: half a period)")
    add_json_option(p)


STALL_S = 100e-6            # a gap between two clock readings longer than this is a stall
SPIN_SLEEP_FRACTION = 0.1   # of each period the stall loop sleeps (the kernel's real-time cap is 95 %)


def spin_stalls_s(duration_s: float, period_s: float, threshold_s: float = STALL_S) -> tuple[np.ndarray, np.ndarray]:
    """(start, length) in s from the loop's start of every stall longer than `threshold_s` seen by
    a loop that spins on the clock for `duration_s`, sleeping SPIN_SLEEP_FRACTION of each period
    (the part of a sleep beyond what was asked counts as a stall)."""
    clock = time.perf_counter
    starts: list[float] = []
    lengths: list[float] = []
    nap = SPIN_SLEEP_FRACTION * period_s
    t0 = last = clock()
    end = t0 + duration_s
    next_nap = t0 + period_s - nap
    while last < end:
        t = clock()
        if t - last > threshold_s:
            starts.append(last - t0)
            lengths.append(t - last)
        last = t
        if t >= next_nap:
            time.sleep(nap)
            woke = clock()
            if woke - t - nap > threshold_s:
                starts.append(t + nap - t0)
                lengths.append(woke - t - nap)
            last = woke
            next_nap += period_s
            if next_nap < woke:   # a long stall: keep the phase, skip the naps it swallowed
                next_nap += np.ceil((woke - next_nap) / period_s) * period_s
    return np.asarray(starts), np.asarray(lengths)


def missed_periods(starts_s: np.ndarray, lengths_s: np.ndarray, period_s: float, work_s: float) -> int:
    """Periods (on the grid from 0) in which stalls leave less than `work_s` of CPU time: the
    deadlines a loop needing `work_s` per period would miss on this machine with no other fault."""
    stalled: dict[int, float] = {}
    for s, g in zip(starts_s.tolist(), lengths_s.tolist(), strict=True):
        k, end = int(s // period_s), s + g
        while k * period_s < end:
            overlap = min(end, (k + 1) * period_s) - max(s, k * period_s)
            stalled[k] = stalled.get(k, 0.0) + overlap
            k += 1
    slack = period_s - work_s
    return sum(1 for v in stalled.values() if v > slack or (slack <= 0 and v > 0))


def wake_lateness_s(period_s: float, n: int) -> np.ndarray:
    """Lateness (s) of `n` wake-ups of a loop sleeping to absolute deadlines `period_s` apart.

    Deadlines are not re-anchored after a late wake-up (as a control loop keeps its phase), so
    one long stall shows as a run of late wake-ups, each counted.
    """
    late = np.empty(n)
    clock = time.perf_counter
    t_next = clock() + period_s
    for i in range(n):
        while (d := t_next - clock()) > 0:
            time.sleep(d)
        late[i] = clock() - t_next
        t_next += period_s
    return late


def run(args: argparse.Namespace) -> int:
    if args.realtime:
        from pentabot.host.realtime import request_realtime

        for line in request_realtime().lines():
            print(line)
    period_s = args.period_ms * 1e-3
    n = max(1, round(args.duration_s / period_s))
    steal0, wall0 = read_steal_s(), time.monotonic()
    late = wake_lateness_s(period_s, n)
    us = late * 1e6
    table = Table(
        f"bench jitter: {n} wake-ups every {args.period_ms:g} ms, "
        f"{'SCHED_FIFO if granted' if args.realtime else 'normal scheduler'}, "
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs",
        [Column("stat", "lateness"), Column("us", "us", ".0f")],
    )
    for name, q in (("p50", 50), ("p99", 99), ("p99.9", 99.9)):
        table.add(stat=name, us=float(np.percentile(us, q)))
    table.add(stat="max", us=float(us.max()))
    over = int(np.sum(late > period_s))
    half = int(np.sum(late > 0.5 * period_s))
    table.notes.append(f"  wake-ups later than half a period: {half} ({100 * half / n:.3f} %); "
                       f"later than a whole period (a control loop would miss it): {over} ({100 * over / n:.3f} %)")
    meta: dict[str, float | int] = {"period_ms": args.period_ms, "wakeups": n, "late_over_period": over,
                                    "late_over_half_period": half}
    tables = [table]
    if args.spin_s > 0:
        tables.append(stall_table(args, period_s, meta))
    taken = steal_taken_s(steal0, read_steal_s())
    note = steal_note(taken, time.monotonic() - wall0)
    if note is not None and taken is not None:
        tables[-1].notes.append(f"  {note}")
        meta["steal_ms"] = 1e3 * sum(taken.values())
    emit(args, *tables, meta=meta)
    return 0


def stall_table(args: argparse.Namespace, period_s: float, meta: dict[str, float | int]) -> Table:
    """Run the stall measurement; its table (and its figures added to `meta`)."""
    starts, lengths = spin_stalls_s(args.spin_s, period_s)
    dur = args.spin_s
    work_s = period_s / 2 if args.work_us is None else args.work_us * 1e-6
    n_periods = max(1, round(dur / period_s))
    table = Table(f"stalls of a spinning loop ({100 * (1 - SPIN_SLEEP_FRACTION):.0f} % of each period) over "
                  f"{dur:g} s: the machine's floor", [Column("stat", "stall"), Column("value", "value", ".3g")])
    over_ms = int(np.sum(lengths > 1e-3))
    table.add(stat="gaps > 100 us per s", value=len(lengths) / dur)
    table.add(stat="gaps > 1 ms per s", value=over_ms / dur)
    table.add(stat="longest (us)", value=float(lengths.max() * 1e6) if lengths.size else 0.0)
    table.add(stat="stalled (% of time)", value=float(100 * lengths.sum() / dur))
    miss0 = missed_periods(starts, lengths, period_s, 0.0)
    miss_w = missed_periods(starts, lengths, period_s, work_s)
    table.notes.append(f"  {args.period_ms:g} ms deadlines the machine alone makes a loop miss: {miss0} of {n_periods} "
                       f"({100 * miss0 / n_periods:.3f} %) for a cycle that needs no CPU time, {miss_w} "
                       f"({100 * miss_w / n_periods:.3f} %) for one that needs {work_s * 1e6:.0f} us")
    meta.update(stall_s=dur, stalls_over_100us=len(lengths), stalls_over_1ms=over_ms,
                longest_stall_us=float(lengths.max() * 1e6) if lengths.size else 0.0,
                floor_missed_no_work=miss0, floor_missed_with_work=miss_w, floor_work_us=work_s * 1e6,
                floor_periods=n_periods)
    return table
