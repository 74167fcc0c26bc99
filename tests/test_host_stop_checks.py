"""Each stop check of the control loop on its own: one cycle in, a Stop or None out."""

from __future__ import annotations

import time

import numpy as np
import pytest

from pentabot.host.control_loop import ControlLoop, Cycle, LoopConfig, Measurement, Stop
from pentabot.host.safety import StopReason
from pentabot.model.controllers.factory import make_controller
from pentabot.model.scenario import load_scenario
from pentabot.protocol import FaultFlags


class _Link:
    """The parts of a BoardLink the checks read: latched fault flags, reconnect(), the duty cross-check."""

    def __init__(self, faults: int = 0, reconnects: bool = True) -> None:
        self.faults = faults
        self.reconnects = reconnects
        self.reconnect_calls = 0
        self.duty_mismatch: str | None = None
        self.unconfirmed_s: float | None = None   # the age of the oldest unconfirmed frame (None: not known)

    def reconnect(self, timeout_s: float) -> None:
        self.reconnect_calls += 1
        if not self.reconnects:
            raise OSError(f"port did not come back within {timeout_s} s")


class _Telemetry:
    def __init__(self, faults: int) -> None:
        self.faults = faults


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("2d")


class _NoVision:
    """The checks never measure: a camera would only slow these tests down."""

    def measure(self) -> Measurement:
        raise AssertionError("a stop check measured")


def _loop(scenario, link=None, **cfg) -> ControlLoop:
    return ControlLoop(scenario, vision=_NoVision(), controller=make_controller("pid", scenario), link=link,
                       target_at=lambda t: scenario.workspace_center_m, config=LoopConfig(**cfg))


def _cycle(scenario, pos_m=None, valid=True, t_s=0.0, **kw) -> Cycle:
    pos = np.asarray(scenario.workspace_center_m if pos_m is None else pos_m, dtype=float)
    m = Measurement(pos_m=pos, vel_m_s=np.zeros_like(pos), valid=valid, t_s=t_s,
                    t_capture=0.0, t_detect=0.0, t_estimate=0.0)
    return Cycle(k=0, t_s=t_s, m=m, target=pos, **kw)


def test_ball_lost_counts_distinct_frames_and_resets_on_a_detection(scenario):
    loop = _loop(scenario, lost_frames_limit=3)
    assert loop.check_ball_lost(_cycle(scenario, valid=False, t_s=0.00)) is None
    assert loop.check_ball_lost(_cycle(scenario, valid=False, t_s=0.00)) is None  # same frame seen twice
    assert loop.check_ball_lost(_cycle(scenario, valid=False, t_s=0.01)) is None
    assert loop.check_ball_lost(_cycle(scenario, valid=True, t_s=0.02)) is None  # found again: count restarts
    for i in range(2):
        assert loop.check_ball_lost(_cycle(scenario, valid=False, t_s=0.03 + 0.01 * i)) is None
    stop = loop.check_ball_lost(_cycle(scenario, valid=False, t_s=0.05))
    assert stop == Stop(StopReason.BALL_LOST, {"n": 3})


def test_out_of_workspace_allows_the_margin_and_ignores_invalid_frames(scenario):
    loop = _loop(scenario, workspace_margin_m=0.002)
    hi = np.asarray(scenario.workspace_center_m) + np.asarray(scenario.workspace_size_m) / 2
    assert loop.check_out_of_workspace(_cycle(scenario, pos_m=hi + 0.001)) is None
    assert loop.check_out_of_workspace(_cycle(scenario, pos_m=hi + 0.01, valid=False)) is None
    stop = loop.check_out_of_workspace(_cycle(scenario, pos_m=hi + [0.0, 0.003]))
    assert stop is not None and stop.reason is StopReason.OUT_OF_WORKSPACE
    assert stop.detail["pos_mm"] == np.round((hi + [0.0, 0.003]) * 1e3, 1).tolist()


@pytest.mark.parametrize("bad", ["nan", "inf", "one too many"])
def test_non_finite_or_misshapen_action_stops(scenario, bad):
    n = len(scenario.coil_centers_m)
    action = {"nan": [np.nan] + [0.0] * (n - 1), "inf": [0.0] * (n - 1) + [np.inf], "one too many": [0.1] * (n + 1)}
    loop = _loop(scenario)
    stop = loop.check_action_finite(_cycle(scenario, action=np.asarray(action[bad], dtype=float)))
    assert stop is not None and stop.reason is StopReason.POLICY_NAN


def test_finite_action_passes(scenario):
    n = len(scenario.coil_centers_m)
    assert _loop(scenario).check_action_finite(_cycle(scenario, action=np.full(n, 0.5))) is None


def test_link_check_passes_a_good_send_and_recovers_a_lost_link(scenario):
    link = _Link()
    loop = _loop(scenario, link=link)
    assert loop.check_link(_cycle(scenario)) is None
    assert link.reconnect_calls == 0
    cyc = _cycle(scenario, send_error=OSError("write failed"), telem=_Telemetry(0))
    assert loop.check_link(cyc) is None
    assert link.reconnect_calls == 1 and cyc.telem is None  # the cycle goes on without telemetry


def test_link_check_stops_when_the_link_stays_lost(scenario):
    loop = _loop(scenario, link=_Link(reconnects=False))
    stop = loop.check_link(_cycle(scenario, send_error=OSError("write failed")))
    assert stop == Stop(StopReason.SERIAL_ERROR, {"detail": "write failed"})


def test_link_check_names_a_latched_board_fault_before_reconnecting(scenario):
    link = _Link(faults=int(FaultFlags.COMM_TIMEOUT))
    stop = _loop(scenario, link=link).check_link(_cycle(scenario, send_error=OSError("nak")))
    assert stop == Stop(StopReason.FIRMWARE_FAULT, {"detail": "comm_timeout"})
    assert link.reconnect_calls == 0


def test_firmware_fault_check_reads_the_telemetry_flags(scenario):
    loop = _loop(scenario)
    assert loop.check_firmware_fault(_cycle(scenario)) is None  # no telemetry this cycle
    assert loop.check_firmware_fault(_cycle(scenario, telem=_Telemetry(0))) is None
    flags = int(FaultFlags.LOOP_OVERRUN | FaultFlags.EMERGENCY_STOP)
    stop = loop.check_firmware_fault(_cycle(scenario, telem=_Telemetry(flags)))
    assert stop == Stop(StopReason.FIRMWARE_FAULT, {"detail": "emergency_stop, loop_overrun"})


def test_checks_run_in_order_and_the_first_stop_wins(scenario):
    loop = _loop(scenario)
    seen = []

    def first(cyc):
        seen.append("first")
        return Stop(StopReason.CAMERA_ERROR, {"detail": "x"})

    def second(cyc):
        seen.append("second")
        return None

    loop.send_checks.insert(0, first)
    loop.send_checks.insert(1, second)
    stop = ControlLoop._first_stop(loop.send_checks, _cycle(scenario))
    assert stop is not None and stop.reason is StopReason.CAMERA_ERROR
    assert seen == ["first"]


def test_duty_mismatch_stops_on_what_the_link_cross_check_found(scenario):
    link = _Link()
    link.duty_mismatch = None
    loop = _loop(scenario, link=link)
    assert loop.check_duty_mismatch(_cycle(scenario)) is None
    link.duty_mismatch = "the board processed a frame this host did not send"
    stop = loop.check_duty_mismatch(_cycle(scenario))
    assert isinstance(stop, Stop) and stop.reason is StopReason.DUTY_MISMATCH and stop.reason.is_fault
    assert "did not send" in stop.detail["detail"]
    assert loop.check_duty_mismatch in loop.send_checks


def _at(scenario, k: int) -> Cycle:
    return Cycle(**{**_cycle(scenario).__dict__, "k": k})


def test_link_stall_stops_once_the_board_confirms_nothing_for_the_limit(scenario, monkeypatch):
    link = _Link()
    loop = _loop(scenario, link=link, link_stall_s=0.25)
    assert loop.check_link_stall(_at(scenario, 3)) is None           # a link without the figure (None)
    link.unconfirmed_s = 0.002                                          # a round trip: healthy
    assert loop.check_link_stall(_at(scenario, 3)) is None
    link.unconfirmed_s = 0.7                                            # a board 700 ms behind
    stop = loop.check_link_stall(_at(scenario, 5))
    assert isinstance(stop, Stop) and stop.reason is StopReason.LINK_STALL and stop.reason.is_fault
    assert "700 ms" in stop.detail["detail"] and "behind" in stop.detail["detail"]
    assert loop.check_link_stall in loop.send_checks
    # A run's first sends: what is pending then was sent before this loop drove the board (a
    # clear_fault before ~0.6 s of start-up work); at 1 ms the answer to the first send may come
    # cycles later (the bench at SCHED_FIFO stopped at cycle 1): the stall counts from the first send.
    clock = [100.0]
    monkeypatch.setattr(time, "monotonic", lambda: clock[0])
    loop = _loop(scenario, link=link, link_stall_s=0.25)
    assert loop.check_link_stall(_at(scenario, 0)) is None
    clock[0] += 0.001
    link.unconfirmed_s = 0.701
    assert loop.check_link_stall(_at(scenario, 1)) is None
    clock[0] += 0.2
    assert loop.check_link_stall(_at(scenario, 201)) is None
    clock[0] += 0.1                                                     # 301 ms since the first send
    stop = loop.check_link_stall(_at(scenario, 301))
    assert stop is not None and stop.reason is StopReason.LINK_STALL and "301 ms" in stop.detail["detail"]
    # in lock step the loop waits for every answer itself: no stall check
    assert _loop(scenario, link=link, lockstep=True, realtime=False).check_link_stall(_cycle(scenario)) is None


class _WildController:
    """Actions beyond [-1, 1] on both sides, and inside it, cycle after cycle."""

    name = "wild"

    def __init__(self, n_coils: int) -> None:
        self.k = 0
        self.n = n_coils

    def reset(self) -> None:
        self.k = 0

    def act(self, inp) -> np.ndarray:
        self.k += 1
        base = np.array([2.5, -1.0, 0.3, -7.0, 1.0, -0.999999, 1.0000001])
        return np.roll(base, self.k)[: self.n] * (1 if self.k % 2 else -1)


class _SendLink:
    def __init__(self) -> None:
        self.sent: list[np.ndarray] = []

    def set_duties(self, duties) -> int:
        self.sent.append(np.array(duties, dtype=float))
        return len(self.sent)

    def stop(self) -> None:
        pass


class _StillVision:
    def __init__(self, scenario) -> None:
        self.pos = np.asarray(scenario.workspace_center_m, float)
        self.k = 0

    def measure(self) -> Measurement:
        self.k += 1
        return Measurement(self.pos.copy(), np.zeros_like(self.pos), True, self.k * 0.01, 0.0, 0.0, 0.0)


def test_the_duties_sent_are_the_action_clipped_to_the_unit_range(scenario):
    """The loop clips each action in plain floats: what it sends and records is np.clip's."""
    n = len(scenario.coil_centers_m)
    ctrl, link = _WildController(n), _SendLink()
    loop = ControlLoop(scenario, _StillVision(scenario), ctrl, link, lambda t: scenario.workspace_center_m,
                       LoopConfig(period_s=0.01, duration_s=0.08, realtime=False))
    res = loop.run()
    assert res.cycles == 8 and len(link.sent) == 8
    ref = _WildController(n)
    for k, sent in enumerate(link.sent):
        want = np.clip(ref.act(None), -1.0, 1.0)
        np.testing.assert_array_equal(sent[:n], want)
        np.testing.assert_array_equal(sent[n:], 0.0)
        np.testing.assert_array_equal(res.duty[k], want)
