"""Time the hypervisor took from this machine's CPUs during a run ("steal", /proc/stat).

On a virtual machine a vCPU can stop for milliseconds while the host runs something else;
no priority inside the guest prevents it, so a real-time process there misses its deadline
without any fault of its own. `pentabot hil` samples the steal counters beside the run
(a thread of its idle parent process, every SAMPLE_S) so its report can say how much was
taken and which deadline misses coincide with it.

The counters tick in USER_HZ (1/100 s on Linux), so a stall is seen to ±10 ms: a miss is
attributed when steal was counted in the samples that span its gap, widened by one tick.
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import numpy as np

PROC_STAT = Path("/proc/stat")
SAMPLE_S = 0.005
STEAL_FIELD = 8          # cpuN user nice system idle iowait irq softirq steal ...
TICK_S = 1.0 / (os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100)


def read_steal_s(path: Path = PROC_STAT) -> dict[str, float] | None:
    """Steal time so far per CPU ("cpu0", "cpu1", ...) in seconds, or None where the kernel does
    not report it (no /proc/stat, or a line without the steal field)."""
    try:
        text = path.read_text()
    except OSError:
        return None
    out: dict[str, float] = {}
    for line in text.splitlines():
        if not line.startswith("cpu") or line.startswith("cpu "):
            continue
        parts = line.split()
        if len(parts) <= STEAL_FIELD:
            return None
        out[parts[0]] = int(parts[STEAL_FIELD]) * TICK_S
    return out or None


class StealMonitor:
    """Samples every CPU's steal counter on CLOCK_MONOTONIC in a daemon thread, from start() to
    stop(). `samples()` gives (t_s (N,), steal_s (N, n_cpus)) cumulative since start."""

    def __init__(self, period_s: float = SAMPLE_S, path: Path = PROC_STAT) -> None:
        self.period_s = period_s
        self.path = path
        self.cpus: list[str] = []
        self._t: list[float] = []
        self._rows: list[list[float]] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def available(self) -> bool:
        return bool(self.cpus)

    def start(self) -> StealMonitor:
        first = read_steal_s(self.path)
        if first is None:
            return self   # not reported here: nothing to sample, the report says so
        self.cpus = sorted(first, key=lambda c: int(c[3:]) if c[3:].isdigit() else 0)
        self._base = [first[c] for c in self.cpus]
        self._note(first)
        self._thread = threading.Thread(target=self._run, name="steal-monitor", daemon=True)
        self._thread.start()
        return self

    def _note(self, now: dict[str, float]) -> None:
        self._t.append(time.monotonic())
        self._rows.append([now.get(c, b) - b for c, b in zip(self.cpus, self._base, strict=True)])

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            now = read_steal_s(self.path)
            if now is not None:
                self._note(now)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
            now = read_steal_s(self.path)
            if now is not None:
                self._note(now)

    def samples(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self._t), np.array(self._rows).reshape(len(self._t), len(self.cpus))


def steal_in(t_s: np.ndarray, steal_s: np.ndarray, t0: float, t1: float) -> float:
    """Steal (s, all CPUs together) counted between the last sample at or before t0 - one tick
    and the first at or after t1 + one tick: the counters' resolution is a tick."""
    if t_s.size < 2:
        return 0.0
    total = steal_s.sum(axis=1)
    i0 = max(int(np.searchsorted(t_s, t0 - TICK_S, side="right")) - 1, 0)
    i1 = min(int(np.searchsorted(t_s, t1 + TICK_S, side="left")), t_s.size - 1)
    return float(total[i1] - total[i0])


def steal_taken_s(before: dict[str, float] | None, after: dict[str, float] | None) -> dict[str, float] | None:
    """Steal per CPU (s) between two read_steal_s readings, or None where either is missing."""
    if before is None or after is None:
        return None
    return {c: after[c] - before.get(c, after[c]) for c in after}


def steal_note(taken: dict[str, float] | None, wall_s: float) -> str | None:
    """One line on the steal per CPU `taken` (steal_taken_s) over `wall_s`, or None where the
    kernel does not report it."""
    if taken is None or wall_s <= 0:
        return None
    total = sum(taken.values())
    share = 100 * total / (wall_s * max(len(taken), 1))
    per = ", ".join(f"{c} {1e3 * v:.0f}" for c, v in sorted(taken.items()))
    return (f"hypervisor steal: {1e3 * total:.0f} ms taken from the CPUs in {wall_s:.1f} s ({per} ms; {share:.1f} % "
            "of their time): a virtual machine's vCPU stopped from outside, which no priority inside prevents")

