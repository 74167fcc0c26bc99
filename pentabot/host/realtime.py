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
from dataclasses import dataclass, field
from pathlib import Path

MCL_CURRENT, MCL_FUTURE = 1, 2  # <sys/mman.h> on Linux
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
    try:
        runtime = int(Path("/proc/sys/kernel/sched_rt_runtime_us").read_text())
        period = int(Path("/proc/sys/kernel/sched_rt_period_us").read_text())
        if runtime >= 0:
            report.scheduler += f" (the kernel caps real-time tasks at {100 * runtime / period:.0f} % of a CPU)"
    except (OSError, ValueError):
        pass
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
