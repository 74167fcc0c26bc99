"""`pentabot run --realtime`: ask the OS for what a control loop needs to hold its deadline, and
say what it got.

Three requests, each allowed to fail on its own (a laptop user without privileges still gets
a running loop, and a line saying why it may miss deadlines):
  - SCHED_FIFO at a given priority: the loop preempts every normal process the moment its
    sleep ends (needs root, CAP_SYS_NICE, or an rtprio limit: `@dialout - rtprio 80` in
    /etc/security/limits.d/);
  - CPU affinity: one CPU (an isolated one, from isolcpus=, when there is one), so the loop
    does not migrate and its caches stay warm;
  - mlockall(MCL_CURRENT | MCL_FUTURE): no page fault can stall a cycle (needs the memlock
    limit: `ulimit -l unlimited`, or `memlock` in limits.d).
Python's cyclic garbage collector is also frozen (gc.freeze: what exists now is never scanned
again), which removes most of its pauses from the loop, and the GIL switch interval shortened
to 0.1 ms, so a loop woken while a helper thread holds the GIL gets it back at once.

Threads started afterwards (the serial link's reader) inherit the policy and the affinity.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import resource
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

MCL_CURRENT, MCL_FUTURE = 1, 2  # <sys/mman.h> on Linux
RT_RUNTIME = Path("/proc/sys/kernel/sched_rt_runtime_us")
RT_PERIOD = Path("/proc/sys/kernel/sched_rt_period_us")
# The share of the kernel's real-time cap a SCHED_FIFO loop allows itself (CpuBudget): 0.9 of
# 95 % is 85.5 % of a CPU, which leaves the cap's own accounting (per CPU, per second) a margin.
BUDGET_OF_CAP = 0.9
# The CPU time the loop may run ahead of its budget (a slow cycle, the first ones): by default
# cap - share of the kernel's 1 s accounting period (95 ms at 0.855 of 0.95), the most a full
# bucket plus a second's refill can spend without passing the cap in any period. A 20 ms burst
# made a quiet 10 ms loop (27 % of a CPU) sleep after single slow cycles: 15 sleeps, 11 missed
# deadlines in 28 s, where no throttling was near.
BUDGET_BURST_OF_PERIOD = 1.0 - BUDGET_OF_CAP
SWITCH_INTERVAL_S = 1e-4        # the GIL switch interval under --realtime (see request_realtime)
DEFAULT_PRIORITY = 50           # the threaded IRQ handlers' level; below the kernel's watchdogs (99)


@dataclass
class RealtimeReport:
    """What was asked for and what was granted, one line per request."""

    scheduler: str = "not requested"
    affinity: str = "not requested"
    memory: str = "not requested"
    gc: str = "not requested"
    gil: str = "not requested"
    granted: list[str] = field(default_factory=list)
    refused: list[str] = field(default_factory=list)
    rt_cap_share: float | None = None   # the kernel's real-time cap of a CPU (rt_cap_share()) under SCHED_FIFO

    def cpu_budget_share(self) -> float | None:
        """The CPU share the loop keeps its process under (CpuBudget), or None: only a
        SCHED_FIFO process under a kernel cap needs one."""
        if "scheduler" not in self.granted or self.rt_cap_share is None:
            return None
        return BUDGET_OF_CAP * self.rt_cap_share

    def lines(self) -> list[str]:
        return [f"realtime: scheduler {self.scheduler}", f"realtime: cpu {self.affinity}",
                f"realtime: memory {self.memory}", f"realtime: gc {self.gc}", f"realtime: gil {self.gil}"]


def _isolated_cpus() -> set[int]:
    """CPUs the kernel keeps free of other tasks (isolcpus=), from sysfs; empty when none."""
    try:
        text = Path("/sys/devices/system/cpu/isolated").read_text().strip()
    except OSError:
        return set()
    cpus: set[int] = set()
    for part in filter(None, text.split(",")):
        a, _, b = part.partition("-")
        cpus.update(range(int(a), int(b or a) + 1))
    return cpus


def _limit_text(which: int, unit: str = "") -> str:
    soft, _ = resource.getrlimit(which)
    return "unlimited" if soft == resource.RLIM_INFINITY else f"{soft}{unit}"


def request_scheduler(report: RealtimeReport, priority: int) -> None:
    if not hasattr(os, "sched_setscheduler"):
        report.scheduler = "SCHED_FIFO refused: this OS has no sched_setscheduler"
        report.refused.append("scheduler")
        return
    top = os.sched_get_priority_max(os.SCHED_FIFO)
    prio = max(1, min(int(priority), top))
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
    except PermissionError:
        limit = _limit_text(resource.RLIMIT_RTPRIO)
        report.scheduler = (f"SCHED_FIFO {prio} refused (no permission; rtprio limit {limit}): run as root, "
                            "give python CAP_SYS_NICE, or set rtprio in /etc/security/limits.d/; "
                            "staying on SCHED_OTHER")
        report.refused.append("scheduler")
        return
    except OSError as exc:
        report.scheduler = f"SCHED_FIFO {prio} refused ({exc}); staying on SCHED_OTHER"
        report.refused.append("scheduler")
        return
    got = os.sched_getscheduler(0)
    report.scheduler = f"SCHED_FIFO priority {os.sched_getparam(0).sched_priority}" if got == os.SCHED_FIFO \
        else f"policy {got} (asked SCHED_FIFO)"
    report.rt_cap_share = cap = rt_cap_share()
    if cap is not None:
        report.scheduler += (f" (the kernel caps real-time tasks at {100 * cap:.0f} % of a CPU: sched_rt_runtime_us "
                             f"{rt_cap_text()}; a control loop's CPU budget: {100 * BUDGET_OF_CAP * cap:.0f} %)")
    else:
        report.scheduler += f" (no kernel cap on real-time tasks: sched_rt_runtime_us {rt_cap_text()})"
    report.granted.append("scheduler")


def request_affinity(report: RealtimeReport, cpu: int | None) -> None:
    if not hasattr(os, "sched_setaffinity"):
        report.affinity = "affinity refused: this OS has no sched_setaffinity"
        report.refused.append("affinity")
        return
    allowed = sorted(os.sched_getaffinity(0))
    isolated = sorted(_isolated_cpus() & set(allowed))
    if cpu is None:
        # an isolated CPU if there is one, else the last: CPU 0 takes most interrupts
        cpu, why = (isolated[0], "isolated") if isolated else (allowed[-1], f"of {len(allowed)} allowed, none isolated")
    else:
        why = "as asked"
    if cpu not in allowed:
        report.affinity = f"CPU {cpu} refused: not among the allowed CPUs {allowed}"
        report.refused.append("affinity")
        return
    try:
        os.sched_setaffinity(0, {cpu})
    except OSError as exc:
        report.affinity = f"CPU {cpu} refused ({exc})"
        report.refused.append("affinity")
        return
    report.affinity = f"pinned to CPU {cpu} ({why})"
    report.granted.append("affinity")


def request_locked_memory(report: RealtimeReport) -> None:
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name or "libc.so.6", use_errno=True)
        mlockall = libc.mlockall
    except (OSError, AttributeError):
        report.memory = "mlockall refused: no C library with mlockall here"
        report.refused.append("memory")
        return
    if mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        limit = _limit_text(resource.RLIMIT_MEMLOCK, " bytes")
        report.memory = (f"mlockall refused ({os.strerror(err)}; memlock limit {limit}): raise it with "
                         "`ulimit -l unlimited` or memlock in /etc/security/limits.d/; pages may fault")
        report.refused.append("memory")
        return
    report.memory = "locked (mlockall current and future pages)"
    report.granted.append("memory")


def request_realtime(priority: int = DEFAULT_PRIORITY, cpu: int | None = None,
                     lock_memory: bool = True) -> RealtimeReport:
    """Ask for SCHED_FIFO, one CPU, locked memory and a frozen gc; never raises."""
    report = RealtimeReport()
    request_scheduler(report, priority)
    request_affinity(report, cpu)
    if lock_memory:
        request_locked_memory(report)
    gc.collect()
    gc.freeze()
    report.gc = f"frozen ({gc.get_freeze_count()} objects exempt from collection)"
    # A thread waiting for the GIL asks its holder to let go only after this interval (5 ms by
    # default): the loop, woken by a frame while a helper thread (the link's reader, the log
    # writer) holds it, would wait that long.
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    report.gil = f"switch interval {SWITCH_INTERVAL_S * 1e3:g} ms"
    return report


def rt_cap_share() -> float | None:
    """The kernel's cap on SCHED_FIFO/RR tasks, as a share of each CPU: sched_rt_runtime_us /
    sched_rt_period_us (950000 / 1000000 by default). Past it, every real-time task on the CPU is
    stopped for the rest of the period (~50 ms a second: "sched: RT throttling activated").
    None when it is lifted (-1) or cannot be read."""
    try:
        runtime, period = int(RT_RUNTIME.read_text()), int(RT_PERIOD.read_text())
    except (OSError, ValueError):
        return None
    return runtime / period if runtime >= 0 and period > 0 else None


def rt_cap_text() -> str:
    """sched_rt_runtime_us / sched_rt_period_us as the kernel has them, for a report line."""
    try:
        return f"{RT_RUNTIME.read_text().strip()} of {RT_PERIOD.read_text().strip()}"
    except OSError:
        return "unknown"


class CpuBudget:
    """Keeps this process under a share of one CPU, so the kernel's real-time cap never stops it.

    A token bucket on the process's CPU time (all its threads: under --realtime the loop, the
    link's reader and the log writer are SCHED_FIFO on one CPU and share the cap): it fills at
    `share` of the wall time, up to `burst_s`, and what the process runs drains it. A loop that
    asks `debt_s()` after each cycle and sleeps that long (a real sleep, the CPU given up) runs
    at most `share` of any stretch longer than burst_s / (1 - share), so a loop whose work
    exceeds its period misses some deadlines instead of being frozen for ~50 ms once a second
    (which outlasts the board's 100 ms watchdog when it comes twice). `can_spend(s)`: whether
    spinning `s` now keeps it within the budget.
    """

    def __init__(self, share: float, burst_s: float | None = None,
                 cpu_clock: Callable[[], float] = time.process_time,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        if not 0.0 < share <= 1.0:
            raise ValueError(f"a CPU budget is a share in (0, 1], got {share}")
        if burst_s is None:  # share / BUDGET_OF_CAP is the cap: burst = cap - share, of a 1 s period
            burst_s = share * BUDGET_BURST_OF_PERIOD / BUDGET_OF_CAP
        self.share, self.burst_s = float(share), float(burst_s)
        self._cpu_clock, self._clock = cpu_clock, clock
        self._cpu, self._wall = cpu_clock(), clock()
        self.tokens_s = self.burst_s
        self.sleeps, self.slept_s = 0, 0.0

    def _update(self) -> None:
        cpu, wall = self._cpu_clock(), self._clock()
        self.tokens_s = min(self.burst_s, self.tokens_s + self.share * (wall - self._wall) - (cpu - self._cpu))
        self._cpu, self._wall = cpu, wall

    def debt_s(self) -> float:
        """How long to sleep now to be back within the budget (0 when within it)."""
        self._update()
        return -self.tokens_s / self.share if self.tokens_s < 0 else 0.0

    def can_spend(self, cpu_s: float) -> bool:
        """Whether `cpu_s` more of CPU now (a spin) stays within the budget."""
        self._update()
        return self.tokens_s >= cpu_s

    def note_sleep(self, slept_s: float) -> None:
        """Count a sleep taken for the budget (the figures `run --realtime` prints)."""
        self.sleeps += 1
        self.slept_s += slept_s


class CpuMeter:
    """CPU time of this process (all its threads) over a stretch of wall time, as a share of one
    CPU: under SCHED_FIFO the loop, the link's reader and the log writer share the kernel's
    real-time budget of their CPU (sched_rt_runtime_us, 95 %), and past it they are all stopped
    for the rest of each second (the 40-57 ms gaps a loaded 1 ms loop shows)."""

    def __enter__(self) -> CpuMeter:
        self._cpu0, self._own0 = _cpu_s(), time.thread_time()
        self._wall0 = time.perf_counter()
        self.share = self.own_share = float("nan")
        return self

    def __exit__(self, *exc: object) -> None:
        wall = time.perf_counter() - self._wall0
        if wall > 0:
            self.share = (_cpu_s() - self._cpu0) / wall
            self.own_share = (time.thread_time() - self._own0) / wall

    def line(self) -> str:
        text = (f"realtime: the host used {100 * self.share:.0f} % of a CPU during the loop (the loop's thread "
                f"{100 * self.own_share:.0f} %, the others: link reader, log writer, camera grabber)")
        if self.share > 0.9:
            text += ("; SCHED_FIFO tasks above the kernel's real-time cap (95 %) are stopped for the rest of each "
                     "second: do less per cycle, spin less, or lift the cap on a rig (sched_rt_runtime_us = -1)")
        return text


def _cpu_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime
