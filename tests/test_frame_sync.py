"""The control loop on the wall clock, synced to frame arrival: each cycle waits for a frame
in the window anchored at the last frame's arrival, a frame that does not come is a late frame
(the cycle still commands the board), a cycle that writes its command after its start + period
is an overrun. A fake camera hands out frame times, so nothing here depends on the machine."""

from __future__ import annotations

import numpy as np
import pytest

from pentabot.host import control_loop as cl
from pentabot.host.control_loop import ControlLoop, LoopConfig, Measurement
from pentabot.model.controllers.factory import make_controller
from pentabot.model.scenario import load_scenario

PERIOD_S = 0.001


class _Link:
    def __init__(self) -> None:
        self.sent: list[np.ndarray] = []

    def set_duties(self, duties) -> int:
        self.sent.append(np.array(duties))
        return len(self.sent)

    def stop(self) -> None:
        pass


class _Clock:
    """perf_counter for the loop: advanced by the fake camera, plus `work_s` per reading."""

    def __init__(self) -> None:
        self.t = 100.0
        self.work_s = 0.0

    def __call__(self) -> float:
        self.t += self.work_s
        return self.t


class _Camera:
    """A vision whose frames arrive every `frame_period_s`, except the ones in `missing`."""

    def __init__(self, scenario, clock: _Clock, frame_period_s: float, missing=()) -> None:
        self.frame_period_s = frame_period_s
        self.clock = clock
        self.pos = np.asarray(scenario.workspace_center_m, float)
        self.missing = set(missing)
        self.waits: list[tuple[float, float]] = []
        self.index = 0
        self.last: Measurement | None = None

    def _m(self, new: bool) -> Measurement:
        t = self.clock.t
        if new or self.last is None:
            self.last = Measurement(self.pos, np.zeros(2), True, t, t, t, t)
            return self.last
        return Measurement(self.pos, np.zeros(2), True, self.last.t_s, t, t, t, new_frame=False)

    def measure(self) -> Measurement:
        return self._m(True)

    def measure_next(self, not_before: float, until: float) -> Measurement:
        self.waits.append((not_before, until))
        self.index += 1
        arrival = self.last.t_capture + self.frame_period_s if self.last else not_before
        if self.index in self.missing or arrival > until:
            self.clock.t = until
            return self._m(False)
        self.clock.t = max(arrival, not_before)
        return self._m(True)


@pytest.fixture()
def setup(monkeypatch):
    scn = load_scenario("2d")
    clock = _Clock()
    monkeypatch.setattr(cl.time, "perf_counter", clock)
    return scn, clock


def _run(scn, cam, n: int, **cfg) -> tuple[ControlLoop, cl.LoopResult]:
    loop = ControlLoop(scn, cam, make_controller("pid", scn), _Link(), lambda t: scn.workspace_center_m,
                       LoopConfig(period_s=PERIOD_S, duration_s=n * PERIOD_S, realtime=True,
                                  lost_frames_limit=10**6, **cfg))
    return loop, loop.run()


def test_each_cycle_waits_for_the_next_frame_anchored_at_the_last_arrival(setup):
    scn, clock = setup
    cam = _Camera(scn, clock, frame_period_s=PERIOD_S, missing={5})
    loop, res = _run(scn, cam, 20)
    assert res.frame_synced and res.cycles == 20 and len(loop.link.sent) == 20
    assert len(cam.waits) == 19                      # the first cycle takes the newest frame at once
    for not_before, until in cam.waits:
        assert until - not_before == pytest.approx(PERIOD_S)   # A + T - F/2 .. A + 1.5 T
    starts = res.t_s   # frame times: every frame once, in order, one per period
    assert np.all(np.diff(starts) >= 0)
    assert res.late_frames == 1 and res.overruns == 0   # frame 5 did not come: the cycle ran on the old one
    # that cycle ran no detection: its detection, estimation and total are not figures (NaN), the others are
    late = [k for k in range(res.cycles) if np.isnan(res.timings_s["detect"][k])]
    assert late == [5]
    assert np.isnan(res.timings_s["total"][5]) and np.isfinite(res.timings_s["send"][5])
    assert np.all(np.isfinite(np.delete(res.timings_s["total"], 5)))
    # after the late frame the loop re-anchors at the moment it gave up waiting
    nb5, until5 = cam.waits[4]
    assert cam.waits[5][0] == pytest.approx(until5 + PERIOD_S / 2)


def test_a_cycle_that_writes_its_command_after_start_plus_period_is_an_overrun(setup):
    scn, clock = setup
    cam = _Camera(scn, clock, frame_period_s=PERIOD_S)
    clock.work_s = PERIOD_S / 2    # every perf_counter reading costs half a period: each cycle overruns
    _, res = _run(scn, cam, 10)
    assert res.overruns >= 9


def test_a_camera_slower_than_the_loop_or_lock_step_runs_on_the_timer(setup, monkeypatch):
    scn, clock = setup
    monkeypatch.setattr(cl.time, "sleep", lambda s: setattr(clock, "t", clock.t + max(0.0, s)))
    cam = _Camera(scn, clock, frame_period_s=10 * PERIOD_S)
    _, res = _run(scn, cam, 5)
    assert not res.frame_synced and cam.waits == []
    cam = _Camera(scn, clock, frame_period_s=PERIOD_S)
    _, res = _run(scn, cam, 5, frame_sync=False)
    assert not res.frame_synced and cam.waits == []
