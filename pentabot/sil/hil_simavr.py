"""The board of `pentabot hil --board simavr`: the real AVR image in simavr, paced to the wall
clock, behind a pty, with the duties it applies decoded from its registers into a log the HIL
world follows (the emulator's --duty-log format, so the world and the report take either).

`SimavrBoard` offers what `run_hil` uses of the emulator: `port`, `epoch_monotonic_s()`,
`duty_log_path`, `duty_history()` and the process (for the real-time scheduler). Its `speed()`
says how well simavr kept up with the wall clock.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np

from pentabot.errors import PentabotError
from pentabot.firmware.simavr import SimavrProcess, duty_log_epoch_s, read_duty_log

PWM_TOP = 2000


class SimavrBoard:
    """The AVR image built for `baud` in simavr on a pty, paced to the wall clock."""

    def __init__(self, baud: int, build: bool = True) -> None:
        if baud <= 0:
            raise PentabotError("--board simavr needs a real baud rate (it runs the UART as built), not --baud 0")
        self.baud = int(baud)
        self.build = build
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        self._sim: SimavrProcess | None = None
        self.duty_log_path: Path | None = None
        self.summary: dict | None = None
        self._history: tuple[np.ndarray, np.ndarray] = (np.zeros(0), np.zeros((0, 5)))

    def start(self) -> SimavrBoard:
        from pentabot.firmware.avr_stream import elf_for_baud

        if self.build:
            from pentabot.firmware.build import make

            make("simavr", tools=("make", "avr-g++"))
            make("avr", tools=("make", "avr-g++"), PENTABOT_BAUD=self.baud)
        self._tmp = tempfile.TemporaryDirectory(prefix="pentabot-hil-simavr-")
        tmp = Path(self._tmp.name)
        self.duty_log_path = tmp / "duty.csv"
        self._sim = SimavrProcess(elf_for_baud(self.baud), realtime=True, duty_log_path=self.duty_log_path,
                                  summary_path=tmp / "summary.json", log_path=tmp / "harness.log")
        self._sim.start()
        self._epoch_s = duty_log_epoch_s(self.duty_log_path)
        return self

    @property
    def port(self) -> str:
        assert self._sim is not None and self._sim.port is not None, "start() first"
        return self._sim.port

    @property
    def _proc(self):  # the process, as EmulatorProcess has it (run_hil sets its scheduler)
        assert self._sim is not None
        return self._sim._proc

    def epoch_monotonic_s(self) -> float:
        """time.monotonic() at the duty log's t_s = 0."""
        return self._epoch_s

    def duty_history(self) -> tuple[np.ndarray, np.ndarray]:
        """Every change of applied duty: times (N,) in s from the epoch, duties (N, 5) in [-1, 1]."""
        if self.duty_log_path is not None and self.duty_log_path.exists():
            t, counts = read_duty_log(self.duty_log_path)
            self._history = (np.array(t), np.array(counts, dtype=np.float64).reshape(-1, 5) / PWM_TOP)
        return self._history

    def stop(self) -> None:
        if self._sim is not None:
            self.duty_history()
            self.summary = self._sim.stop()
            self._sim = None
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def speed(self) -> str:
        """One line: simulated vs wall time, and how far behind the wall clock it fell."""
        s = self.summary
        if not s or not s.get("wall_s"):
            return "simavr: no summary"
        return (f"simavr: {s['sim_s'] / s['wall_s']:.3f}x real time (simulated {s['sim_s']:.2f} s in "
                f"{s['wall_s']:.2f} s wall), max {s.get('max_behind_ms', float('nan')):.1f} ms behind, "
                f"{100 * s.get('behind_fraction', 0):.1f}% of the pacing checks (every 50 us) > 1 ms behind")

    def behind_verdict(self, stop: str, stop_at_s: float) -> tuple[str, list[str]]:
        """The run's stop reason, and notes, in view of how far simavr fell behind (behind_verdict)."""
        return behind_verdict(self.summary or {}, stop, stop_at_s)

    def __enter__(self) -> SimavrBoard:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


# A stop this long after the last episode of the simulator falling behind is still put down to
# it: the firmware's watchdog (100 ms) and the host's stop checks act within this.
BEHIND_BLAME_S = 0.5


def behind_verdict(summary: dict, stop: str, stop_at_s: float) -> tuple[str, list[str]]:
    """(stop, notes) of a HIL run through simavr, from the harness's summary (first_behind_s /
    last_behind_s: the wall times, s since the epoch, at which the simulation first and last fell
    more than behind_limit_ms behind the wall clock; -1: never; caught_up_s: when the last one
    that ended did; behind_at_end: one lasted to the end) and the host's stop at `stop_at_s`
    (s since the epoch).

    A simulation that far behind no longer shows the firmware the host's timing: the bytes that
    queued in the pty reach it late and in a burst, so a stop that follows (the firmware's
    comm_timeout, a duty cross-check that fails on a board hundreds of frames behind, a link
    timeout) is the simulator's, not the host's. Such a stop becomes `board_behind: ...`, the
    firmware's own reason kept after it; a run that ended by itself gets a note."""
    episodes = int(summary.get("behind_episodes", 0) or 0)
    last = float(summary.get("last_behind_s", -1.0))
    if episodes <= 0 or last < 0:
        return stop, []
    limit = float(summary.get("behind_limit_ms", 50.0))
    worst = float(summary.get("max_behind_ms", float("nan")))
    at = float(summary.get("max_behind_at_s", float("nan")))
    what = (f"simavr fell more than {limit:.0f} ms behind the wall clock {episodes} time(s), first "
            f"{float(summary.get('first_behind_s', last)):.2f} s after it started, last at {last:.2f} s, at most "
            f"{worst:.0f} ms (at {at:.2f} s)")
    if stop.startswith("done"):
        return stop, [f"{what}: the firmware saw the host's commands that late there"]
    # behind when the host stopped: an episode that started before the stop and had not ended
    # BEHIND_BLAME_S before it (the one in progress at the end, or one that ended just before)
    caught_up = float(summary.get("caught_up_s", -1.0))
    ended = caught_up if caught_up >= last and not summary.get("behind_at_end", 0) else float("inf")
    if not math.isfinite(stop_at_s) or (last <= stop_at_s + BEHIND_BLAME_S and ended >= stop_at_s - BEHIND_BLAME_S):
        return (f"board_behind: {what}, before the host stopped at {stop_at_s:.2f} s: the firmware then saw the host's "
                f"commands late and in bursts, so its stop is the simulator's, not the host's (the host's log says: "
                f"{stop})"), []
    return stop, [f"{what}: after the host stopped"]
