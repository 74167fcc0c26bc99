"""`pentabot bench jitter`: how late this machine wakes a periodic loop (a cyclictest in Python).

Before blaming the control loop for a missed deadline, measure what the machine allows: a loop
that does nothing but sleep until its next period (absolute deadlines, as the control loop
does) and records how late each wake-up came. With `--realtime` it asks for what
`pentabot run --realtime` asks for (SCHED_FIFO, one CPU, locked memory) and says what it got,
so the figure is the floor under every `pentabot hil` and `bench latency` result on this
machine: a loop cannot hold a 1 ms deadline where its bare wake-ups are 2 ms late.
A virtual machine's hypervisor or a power-saving CPU shows up here as a long tail.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from pentabot import cli_args as ca
from pentabot.bench.report import Column, Table, add_json_option, emit


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--period-ms", type=ca.number(0.05, 1000.0, unit="ms"), default=1.0,
                   help="loop period, ms (default 1: the fast HIL's period)")
    p.add_argument("--duration-s", type=ca.number(0.01, 3600.0, unit="s"), default=30.0,
                   help="length of the measurement (default 30 s)")
    p.add_argument("--realtime", action="store_true",
                   help="as `run --realtime`: SCHED_FIFO, one CPU, locked memory where permitted (printed)")
    add_json_option(p)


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
    emit(args, table, meta={"period_ms": args.period_ms, "wakeups": n, "late_over_period": over,
                            "late_over_half_period": half})
    return 0
