"""`pentabot bench daemon-soak`: the daemon for a long time on the firmware emulator and the
simulated camera, driven the way people drive it, watched for leaks and missed safety stops.

A run is started (hold, targets or a path), the target is moved live a few times, and the
run ends in one of three ways in turn: stop, emergency stop from a second (watching)
client, or its own end. After each, the emulator's applied duties must be zero: a run that
left a coil on is a missed safety stop. Meanwhile the daemon's resident memory and CPU time
are sampled from /proc. With --fast (default) the simulated world steps as fast as the
machine allows (`--sim-fast`), so 10 simulated minutes take a fraction of that; --realtime
runs the loop at its real period.

Prints: runs and stops of each kind, missed stops, simulated and wall time, the daemon's
memory (start, end, max, slope after warm-up), CPU, the e-stop's board acknowledgement
time, and log sizes per minute of run (CSV, MCAP).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pentabot import cli_args as ca

PAGE_KB = 4096 / 1024


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--minutes", type=ca.number(0, 1440, lo_open=True, unit="min"), default=10.0,
                   help="simulated minutes of runs (default 10)")
    p.add_argument("--run-s", type=ca.number(2, 1800, unit="s"), default=20.0,
                   help="length of each run, simulated s (default 20)")
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--fast", dest="fast", action="store_true", default=True,
                      help="step the world as fast as the machine allows (default)")
    pace.add_argument("--realtime", dest="fast", action="store_false", help="run the loop at its real period")
    p.add_argument("--seed", type=ca.SEED, default=0, help="seed of the targets and of the stop order")
    p.add_argument("--out", default=None, type=ca.output_dir("--out"),
                   help="folder for the daemon's logs (default: a temporary one)")
    p.add_argument("--wall-limit-s", type=ca.number(1, 86400, unit="s"), default=3600.0,
                   help="give up after this much wall time")


@dataclass
class Sample:
    t_s: float
    rss_kb: float
    cpu_s: float


@dataclass
class SoakReport:
    """What a soak saw."""

    runs: int = 0
    ended: dict[str, int] = field(default_factory=lambda: {"stop": 0, "estop": 0, "done": 0, "fault": 0})
    missed_stops: list[str] = field(default_factory=list)
    sim_s: float = 0.0
    wall_s: float = 0.0
    samples: list[Sample] = field(default_factory=list)
    estop_ack_ms: list[float] = field(default_factory=list)
    csv_bytes: int = 0
    mcap_bytes: int = 0
    frames_in_mcap: int = 0
    alive: bool = True
    target_moves: int = 0
    start_s: list[float] = field(default_factory=list)   # time to answer each start request

    def rss_mb(self) -> np.ndarray:
        return np.array([s.rss_kb for s in self.samples]) / 1024

    def rss_slope_mb_per_min(self) -> float:
        """Least-squares slope of resident memory after the first fifth (warm-up)."""
        s = self.samples[len(self.samples) // 5:]
        if len(s) < 3:
            return float("nan")
        t = np.array([x.t_s for x in s]) / 60
        return float(np.polyfit(t - t[0], np.array([x.rss_kb for x in s]) / 1024, 1)[0])

    def cpu_percent(self) -> float:
        if len(self.samples) < 2:
            return float("nan")
        a, b = self.samples[0], self.samples[-1]
        return 100.0 * (b.cpu_s - a.cpu_s) / max(b.t_s - a.t_s, 1e-9)


def proc_sample(pid: int, t0: float) -> Sample:
    """Resident memory and CPU time (user + system) of a process, from /proc."""
    import os

    with open(f"/proc/{pid}/statm") as fh:
        rss_pages = int(fh.read().split()[1])
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    ticks = os.sysconf("SC_CLK_TCK")
    cpu_s = (int(fields[11]) + int(fields[12])) / ticks  # utime, stime (fields 14, 15 of stat)
    return Sample(time.monotonic() - t0, rss_pages * PAGE_KB, cpu_s)


def soak(minutes: float, run_s: float = 20.0, fast: bool = True, seed: int = 0, out: str | Path | None = None,
         wall_limit_s: float = 3600.0, progress: Any = None) -> SoakReport:
    """Drive a spawned daemon for `minutes` simulated minutes; see the module docstring."""
    from pentabot.daemon.client import ApiError, DaemonClient, spawned_daemon
    from pentabot.model.scenario import load_scenario

    rng = np.random.default_rng(seed)
    scn = load_scenario("2d")
    lo, hi = np.asarray(scn.workspace_lo_m), np.asarray(scn.workspace_hi_m)
    inner_lo, inner_hi = lo + 0.25 * (hi - lo), hi - 0.25 * (hi - lo)
    rep = SoakReport()
    holder = tempfile.TemporaryDirectory(prefix="pentabot-soak-") if out is None else None
    folder = Path(holder.name) if holder is not None else Path(str(out))
    endings = ["stop", "estop", "done"]
    t0 = time.monotonic()
    try:
        with spawned_daemon(folder, ("--sim-fast",) if fast else ()) as (client, emu, proc):
            client.timeout_s = 60.0  # a loaded machine answers slowly; a hang still ends the soak
            watcher = DaemonClient(client.base_url, timeout_s=60.0)
            client.take_control("soak")
            rep.samples.append(proc_sample(proc.pid, t0))
            period = float(scn.control_period_s)
            while rep.sim_s < minutes * 60 and time.monotonic() - t0 < wall_limit_s:
                how = endings[rep.runs % 3]
                kind = rep.runs % 3
                if kind == 0:
                    plan: dict[str, Any] = {"hold_m": rng.uniform(inner_lo, inner_hi).tolist(), "duration_s": run_s}
                elif kind == 1:
                    plan = {"targets": {"targets_m": rng.uniform(inner_lo, inner_hi, (3, 2)).tolist(),
                                        "dwell_s": run_s / 3}}
                else:
                    plan = {"path": {"waypoints_m": rng.uniform(inner_lo, inner_hi, (4, 2)).tolist(),
                                     "leg_s": run_s / 8, "laps": 2}}
                t_req = time.monotonic()
                client.post("/api/run/start", plan)
                rep.start_s.append(time.monotonic() - t_req)
                rep.runs += 1
                stop_at = rng.uniform(0.4, 0.9) * run_s / period if how != "done" else None
                moves_at = sorted(rng.uniform(0.1, 0.8, 2) * run_s / period) if kind == 0 else []
                last_sample = time.monotonic()
                while True:
                    st = client.status()
                    run = st["run"] or {}
                    if not run.get("running"):
                        break
                    cycles = run.get("cycles") or 0
                    if moves_at and cycles >= moves_at[0]:
                        moves_at.pop(0)
                        client.post("/api/target", {"target_m": rng.uniform(inner_lo, inner_hi).tolist()})
                        rep.target_moves += 1
                    if stop_at is not None and cycles >= stop_at:
                        if how == "stop":
                            client.post("/api/run/stop")
                        else:
                            ack = watcher.estop()
                            rep.estop_ack_ms.append(float(ack["ack_ms"]))
                            if not ack["acknowledged"]:
                                rep.missed_stops.append(f"run {run.get('id')}: e-stop not acknowledged")
                        stop_at = None
                    if time.monotonic() - last_sample > 1.0:
                        rep.samples.append(proc_sample(proc.pid, t0))
                        last_sample = time.monotonic()
                        client.take_control("soak")  # renews the lease (the client's own token)
                    time.sleep(0.1)
                end = client.wait_for(lambda s: not (s["run"] or {}).get("running"), 10, "the run's end")["run"]
                rep.sim_s += (end.get("cycles") or 0) * period
                reason = end.get("reason", "")
                key = {"stopped": "stop", "emergency_stop": "estop", "done": "done"}.get(reason, "fault")
                rep.ended[key] += 1
                time.sleep(0.05)
                if np.any(emu.applied_duties()[1]):
                    rep.missed_stops.append(f"run {end.get('id')} ({reason}): coils still on after its end")
                if st["state"] == "fault" or key in ("estop", "fault") or client.status()["state"] == "fault":
                    try:
                        client.post("/api/clear_fault")
                    except ApiError as exc:
                        rep.missed_stops.append(f"clear_fault after run {end.get('id')}: {exc}")
                rep.samples.append(proc_sample(proc.pid, t0))
                client.take_control("soak")
                if progress is not None:
                    progress(rep)
            rep.alive = proc.poll() is None
        for f in (folder / "runs").rglob("telemetry.csv"):
            rep.csv_bytes += f.stat().st_size
        for f in (folder / "runs").rglob("telemetry.mcap"):
            rep.mcap_bytes += f.stat().st_size
    finally:
        rep.wall_s = time.monotonic() - t0
        if holder is not None:
            holder.cleanup()
    return rep


def report(rep: SoakReport) -> str:
    rss = rep.rss_mb()
    per_min = rep.sim_s / 60 or float("nan")
    ack = np.array(rep.estop_ack_ms) if rep.estop_ack_ms else np.array([np.nan])
    lines = [
        f"daemon soak: {rep.runs} runs, {rep.sim_s / 60:.1f} simulated min in {rep.wall_s / 60:.1f} wall min "
        f"({rep.sim_s / max(rep.wall_s, 1e-9):.1f}x real time), {rep.target_moves} live target moves",
        f"  ended by: stop {rep.ended['stop']}, e-stop {rep.ended['estop']}, own end {rep.ended['done']}, "
        f"fault {rep.ended['fault']}",
        f"  missed safety stops: {len(rep.missed_stops)}" + "".join(f"\n    {m}" for m in rep.missed_stops),
        f"  daemon alive at the end: {'yes' if rep.alive else 'NO'}",
        f"  resident memory (MB): start {rss[0]:.1f}, end {rss[-1]:.1f}, max {rss.max():.1f}; "
        f"slope after warm-up {rep.rss_slope_mb_per_min():+.2f} MB/min" if rss.size else "  no memory samples",
        f"  CPU: {rep.cpu_percent():.0f}% of one core on average (the machine's other load included in wall time)",
        f"  e-stop, request to board ack (ms): median {np.nanmedian(ack):.1f}, max {np.nanmax(ack):.1f} "
        f"over {len(rep.estop_ack_ms)}",
        f"  start request answered in (s): median {np.median(rep.start_s or [np.nan]):.2f}, "
        f"max {np.max(rep.start_s or [np.nan]):.2f}",
        f"  logs per simulated minute of run: CSV {rep.csv_bytes / per_min / 1e6:.2f} MB, "
        f"MCAP {rep.mcap_bytes / per_min / 1e6:.2f} MB (with camera frames at 2/s wall)",
    ]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    def progress(rep: SoakReport) -> None:
        rss = rep.rss_mb()
        print(f"  {rep.sim_s / 60:5.1f}/{args.minutes:g} sim min, {rep.runs} runs, rss {rss[-1]:.1f} MB, "
              f"missed stops {len(rep.missed_stops)}", flush=True)

    rep = soak(args.minutes, args.run_s, args.fast, args.seed, args.out, args.wall_limit_s, progress)
    print(report(rep))
    return 0 if rep.alive and not rep.missed_stops else 1
