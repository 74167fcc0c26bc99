"""`--spin-us`: the frame-synced loop sleeps until N µs before the next frame is due, then polls
the camera for it (pentabot.host.estimator.VisionPipeline._spin_wait); the option is checked."""

from __future__ import annotations

import numpy as np
import pytest

from pentabot.cli import main
from pentabot.errors import UsageError
from pentabot.host import estimator as est
from pentabot.host.camera import Frame
from pentabot.host.control_loop import ControlLoop, LoopConfig, Measurement
from pentabot.model.controllers.factory import make_controller
from pentabot.model.scenario import load_scenario

PERIOD_S = 0.001


class _Clock:
    def __init__(self) -> None:
        self.t = 50.0

    def __call__(self) -> float:
        self.t += 1e-6   # every reading costs a microsecond: a poll loop moves on
        return self.t


class _Camera:
    """wait_frame as the real cameras do it: the frame due at `due` once it is there, else None at
    `until` (the clock jumps there: a sleep); records every call's `until`."""

    size = (64, 48)

    def __init__(self, clock: _Clock, due: float, frame_period_s: float = PERIOD_S) -> None:
        self.clock, self.due, self.frame_period_s = clock, due, frame_period_s
        self.untils: list[float] = []

    def wait_frame(self, after_index, not_before: float, until: float):
        self.untils.append(until)
        now = self.clock.t
        if max(self.due, not_before) <= max(now, until):
            if self.due > now:
                self.clock.t = max(self.due, not_before)
            return Frame(np.zeros((48, 64, 3), np.uint8), self.clock.t, 7)
        self.clock.t = max(now, until)
        return None


def _pipeline(monkeypatch, cam: _Camera, last_arrival: float | None) -> est.VisionPipeline:
    monkeypatch.setattr(est.time, "perf_counter", cam.clock)
    monkeypatch.setattr(est.os, "sched_yield", lambda: None)
    vp = est.VisionPipeline.__new__(est.VisionPipeline)   # only the waiting is tested: no detector
    vp.camera, vp._last_index = cam, 6
    vp._last = None if last_arrival is None else Measurement(np.zeros(2), np.zeros(2), True, 0.0, last_arrival,
                                                             last_arrival, last_arrival)
    return vp


def test_next_frame_due_counts_whole_frame_periods_from_the_last_arrival(monkeypatch):
    clock = _Clock()
    vp = _pipeline(monkeypatch, _Camera(clock, due=0.0), last_arrival=10.0)
    assert vp.next_frame_due(10.0005) == pytest.approx(10.001)     # F = T: the next frame
    assert vp.next_frame_due(10.0025) == pytest.approx(10.003)     # after missed ones: the next on the grid
    assert vp.next_frame_due(10.001) == pytest.approx(10.001)
    vp._last = None
    assert vp.next_frame_due(10.0005) == 10.0005                   # no frame yet: not_before


def test_spin_wait_sleeps_to_spin_before_the_frame_then_polls_until_it_comes(monkeypatch):
    clock = _Clock()
    clock.t = 10.0002
    cam = _Camera(clock, due=10.001)
    vp = _pipeline(monkeypatch, cam, last_arrival=10.0)
    frame = vp._spin_wait(10.0005, 10.0015, spin_s=200e-6)
    assert frame is not None and frame.index == 7
    assert cam.untils[0] == pytest.approx(10.0008)                 # the sleep ends 200 us before the frame is due
    assert len(cam.untils) > 10                                    # then it polled ...
    assert all(u <= 10.001 + 1e-5 for u in cam.untils[1:])         # ... each poll returning at once (until = now)
    assert clock.t == pytest.approx(10.001, abs=2e-6)              # and took the frame when it came


def test_spin_wait_gives_up_at_until(monkeypatch):
    clock = _Clock()
    clock.t = 10.0002
    cam = _Camera(clock, due=11.0)
    vp = _pipeline(monkeypatch, cam, last_arrival=10.0)
    assert vp._spin_wait(10.0005, 10.0015, spin_s=200e-6) is None
    assert 10.0015 <= clock.t < 10.0016


class _Vision:
    frame_period_s = PERIOD_S

    def __init__(self, scn) -> None:
        self.pos = np.asarray(scn.workspace_center_m, float)
        self.spins: list[float] = []

    def _m(self) -> Measurement:
        import time

        t = time.perf_counter()
        return Measurement(self.pos, np.zeros(2), True, t, t, t, t)

    def measure(self) -> Measurement:
        return self._m()

    def measure_next(self, not_before: float, until: float, spin_s: float = 0.0) -> Measurement:
        self.spins.append(spin_s)
        return self._m()


class _Link:
    def set_duties(self, duties) -> int:
        return 0

    def stop(self) -> None:
        pass


def _loop(scn, vision, spin_s: float) -> ControlLoop:
    return ControlLoop(scn, vision, make_controller("pid", scn), _Link(), lambda t: scn.workspace_center_m,
                       LoopConfig(period_s=PERIOD_S, duration_s=5 * PERIOD_S, realtime=True,
                                  lost_frames_limit=10**6, workspace_margin_m=1.0, spin_s=spin_s))


def test_the_loop_hands_its_spin_to_the_frame_wait_and_refuses_a_spin_not_under_the_period():
    scn = load_scenario("2d")
    vision = _Vision(scn)
    res = _loop(scn, vision, 300e-6).run()
    assert res.cycles == 5 and res.frame_synced
    assert vision.spins == [300e-6] * 4            # every wait after the first frame
    for bad in (PERIOD_S, 2 * PERIOD_S, -1e-6, float("nan")):
        with pytest.raises(UsageError, match="--spin-us"):
            _loop(scn, _Vision(scn), bad).run()


@pytest.mark.parametrize("argv, message", [
    (["--spin-us", "-5"], "must be"),
    (["--spin-us", "abc"], "must be a number"),
    (["--spin-us", "1000", "--period-ms", "1"], "shorter than the 1 ms period"),
    (["--spin-us", "100", "--period-ms", "0"], "needs a paced loop"),
])
def test_bench_latency_refuses_a_bad_spin(capsys, argv, message):
    code = main(["bench", "latency", "--cycles", "5", "--camera-size", "320x240", *argv])
    assert code != 0
    captured = capsys.readouterr()
    assert message in captured.err + captured.out


class _FakeBudget:
    """A CpuBudget that owes nothing at the start (call 1), 2 ms after cycles 1 and 3 (calls 3, 5)
    and forbids the spin after cycle 3."""

    def __init__(self, share: float) -> None:
        self.share, self.calls, self.sleeps, self.slept_s = share, 0, 0, 0.0

    def debt_s(self) -> float:
        self.calls += 1
        return 0.002 if self.calls in (3, 5) else 0.0

    def can_spend(self, cpu_s: float) -> bool:
        return self.calls < 5

    def note_sleep(self, slept_s: float) -> None:
        self.sleeps += 1
        self.slept_s += slept_s


def test_the_loop_sleeps_what_its_cpu_budget_owes_and_drops_the_spin_past_it(monkeypatch):
    import pentabot.host.control_loop as cl

    monkeypatch.setattr(cl, "CpuBudget", _FakeBudget)
    slept: list[float] = []
    monkeypatch.setattr(cl.time, "sleep", lambda s: slept.append(s))
    scn = load_scenario("2d")
    vision = _Vision(scn)
    loop = ControlLoop(scn, vision, make_controller("pid", scn), _Link(), lambda t: scn.workspace_center_m,
                       LoopConfig(period_s=PERIOD_S, duration_s=6 * PERIOD_S, realtime=True, lost_frames_limit=10**6,
                                  workspace_margin_m=1.0, spin_s=300e-6, cpu_budget_share=0.8))
    res = loop.run()
    assert res.cycles == 6
    assert slept == [0.002, 0.002]                  # the debt, after cycles 1 and 3 (index 1 and 3)
    assert res.budget_sleeps == 2
    assert vision.spins == [300e-6] * 3 + [0.0] * 2  # no spin once the budget says it cannot be spent
    # without a share (no SCHED_FIFO, or the cap lifted) there is no budget at all
    plain = _loop(scn, _Vision(scn), 0.0)
    assert plain.run().budget_sleeps == 0 and plain.budget is None


def test_the_start_up_work_and_its_cpu_debt_come_before_the_first_command(monkeypatch):
    """With a budget the hold solve and the handover are done from a first frame before cycle 0,
    and the CPU they took is slept off (the board's watchdog is not armed until the first command)."""
    import pentabot.host.control_loop as cl

    events: list[str] = []

    class Budget(_FakeBudget):
        def debt_s(self) -> float:
            self.calls += 1
            return 0.004 if self.calls <= 2 else 0.0   # start-up debt: two sleeps, then paid

    class Link(_Link):
        def set_duties(self, duties) -> int:
            events.append("send")
            return 0

    monkeypatch.setattr(cl, "CpuBudget", Budget)
    monkeypatch.setattr(cl.time, "sleep", lambda s: events.append(f"sleep {s:g}"))
    scn = load_scenario("2d")
    loop = ControlLoop(scn, _Vision(scn), make_controller("pid", scn), Link(), lambda t: scn.workspace_center_m,
                       LoopConfig(period_s=PERIOD_S, duration_s=2 * PERIOD_S, realtime=True, lost_frames_limit=10**6,
                                  workspace_margin_m=1.0, cpu_budget_share=0.8))
    solved: list[int] = []
    monkeypatch.setattr(loop, "_initial_previous_action", lambda pos: solved.append(len(events)) or np.zeros(2))
    assert loop.run().cycles == 2
    assert solved == [0]                                   # the hold solve before anything was sent
    assert events[:3] == ["sleep 0.004", "sleep 0.004", "send"]
