"""The CPU budget that keeps a SCHED_FIFO host under the kernel's real-time cap: a token bucket
on the process's CPU time (fake clocks here: deterministic), the cap read from /proc, and the
loop sleeping its debt after a cycle instead of running into the cap."""

from __future__ import annotations

import pytest

from pentabot.host import realtime
from pentabot.host.realtime import CpuBudget, RealtimeReport


class Clocks:
    """A wall clock and a CPU clock the test moves by hand."""

    def __init__(self) -> None:
        self.wall = self.cpu = 0.0

    def run(self, cpu_s: float, wall_s: float | None = None) -> None:
        self.cpu += cpu_s
        self.wall += cpu_s if wall_s is None else wall_s


def make(share: float = 0.8, burst_s: float = 0.01) -> tuple[CpuBudget, Clocks]:
    c = Clocks()
    return CpuBudget(share, burst_s, cpu_clock=lambda: c.cpu, clock=lambda: c.wall), c


def test_a_loop_within_its_share_owes_nothing():
    budget, c = make(0.8)
    for _ in range(1000):
        c.run(0.0007, 0.001)   # 70 % of each 1 ms period
        assert budget.debt_s() == 0.0


def test_a_loop_above_its_share_owes_sleep_that_brings_it_back_to_the_share():
    budget, c = make(0.8, burst_s=0.01)
    # 100 % of the CPU: the burst lasts 10 ms / (1 - 0.8) = 50 ms, then every period owes sleep
    owed = [0.0]
    for _ in range(200):
        c.run(0.001)
        debt = budget.debt_s()
        if debt:
            c.run(0.0, debt)   # the loop sleeps it: wall time passes, no CPU
            budget.note_sleep(debt)
        owed.append(debt)
    assert owed[49] == 0.0 and owed[60] > 0.0
    # after the burst the process ran at exactly its share: 1 ms of CPU per 1.25 ms of wall
    assert owed[100] == pytest.approx(0.001 / 0.8 - 0.001)
    assert budget.sleeps == sum(1 for d in owed if d) and budget.slept_s == pytest.approx(sum(owed))
    # over the whole run the share is at most share + burst / wall
    assert c.cpu <= 0.8 * c.wall + 0.01 + 1e-12


def test_idle_time_refills_the_bucket_only_up_to_the_burst():
    budget, c = make(0.5, burst_s=0.004)
    c.run(0.0, 10.0)          # a long idle stretch (the loop asks after every cycle)
    assert budget.debt_s() == 0.0 and budget.tokens_s == pytest.approx(0.004)
    c.run(0.010, 0.010)      # 10 ms of CPU in 10 ms: 4 ms burst + 5 ms earned < 10 ms used
    assert budget.debt_s() == pytest.approx((0.010 - 0.004 - 0.005) / 0.5)


def test_a_spin_is_allowed_only_within_the_budget():
    budget, c = make(0.8, burst_s=0.001)
    assert budget.can_spend(0.0005)
    c.run(0.0012, 0.0012)     # 1.2 ms used, 0.96 ms earned, 1 ms burst: 0.76 ms left
    assert budget.can_spend(0.0007) and not budget.can_spend(0.0008)


def test_the_share_must_be_a_fraction_of_a_cpu():
    for bad in (0.0, -0.1, 1.5):
        with pytest.raises(ValueError, match="share"):
            CpuBudget(bad)


def test_the_kernel_cap_is_read_and_a_lifted_cap_means_no_budget(tmp_path, monkeypatch):
    runtime, period = tmp_path / "runtime", tmp_path / "period"
    monkeypatch.setattr(realtime, "RT_RUNTIME", runtime)
    monkeypatch.setattr(realtime, "RT_PERIOD", period)
    runtime.write_text("950000\n")
    period.write_text("1000000\n")
    assert realtime.rt_cap_share() == pytest.approx(0.95)
    assert realtime.rt_cap_text() == "950000 of 1000000"
    report = RealtimeReport(granted=["scheduler"], rt_cap_share=realtime.rt_cap_share())
    assert report.cpu_budget_share() == pytest.approx(realtime.BUDGET_OF_CAP * 0.95)
    runtime.write_text("-1\n")   # a rig owner lifted it (sysctl kernel.sched_rt_runtime_us=-1)
    assert realtime.rt_cap_share() is None
    assert RealtimeReport(granted=["scheduler"], rt_cap_share=None).cpu_budget_share() is None
    # no SCHED_FIFO: the normal scheduler never throttles, no budget either
    assert RealtimeReport(refused=["scheduler"], rt_cap_share=0.95).cpu_budget_share() is None
    runtime.unlink()
    assert realtime.rt_cap_share() is None and realtime.rt_cap_text() == "unknown"


def test_the_default_burst_lets_a_light_loop_ride_out_a_slow_cycle_and_still_bounds_each_second():
    """A 10 ms loop at 27 % of a CPU must not sleep after one 13 ms cycle (a missed deadline for
    nothing), and a loop at 100 % must still stay under the kernel's cap in every 1 s period."""
    c = Clocks()
    share = realtime.BUDGET_OF_CAP * 0.95
    budget = CpuBudget(share, cpu_clock=lambda: c.cpu, clock=lambda: c.wall)
    assert budget.burst_s == pytest.approx(0.95 - share)
    for k in range(300):
        c.run(0.013 if k == 150 else 0.0027, 0.010 if k != 150 else 0.013)
        assert budget.debt_s() == 0.0
    busy = CpuBudget(share, cpu_clock=lambda: c.cpu, clock=lambda: c.wall)
    start_cpu, start_wall = c.cpu, c.wall
    while c.wall - start_wall < 1.0:   # flat out, sleeping the debt: never past 0.95 s of CPU in the second
        c.run(0.001)
        c.run(0.0, busy.debt_s())
    assert c.cpu - start_cpu <= 0.95 + 1e-3
