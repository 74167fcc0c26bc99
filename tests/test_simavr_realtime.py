"""The real AVR firmware in simavr against the real-time goals (issue 10): 1,000 set_duties/s
with every acknowledgement at 500 kBd and 1 Mbaud, continuous garbage at 1 Mbaud drained
without overrun, a refused replay, the interrupt-driven cut-off of a hung main loop, and the
reset cause and recovery time through the stock Mega bootloader.

The harness feeds the frames itself in simulated time (`--inject`) and runs unpaced, so the
figures do not depend on how loaded the machine is; every time below is simulated.
"""

from __future__ import annotations

import subprocess

import pytest

from pentabot import protocol as proto
from pentabot.firmware.avr_stream import (
    bootloader_watchdog_reset,
    garbage_stream,
    hung_loop_cutoff,
    run_stream,
    set_duties_stream,
    stream_set_duties,
)
from pentabot.firmware.simavr import CPU_HZ, STOCK_MEGA_BOOTLOADER

from conftest import BUILD, ROOT

pytestmark = pytest.mark.avr


def build_for(baud: int) -> None:
    proc = subprocess.run(["make", "-C", str(ROOT / "firmware"), f"BUILD={BUILD}", f"PENTABOT_BAUD={baud}", "avr"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]


@pytest.fixture(scope="module")
def simavr_built(build_target):
    build_target("simavr")
    for baud in (500000, 1000000):
        build_for(baud)


@pytest.mark.parametrize("baud", [500000, 1000000])
def test_1000_set_duties_per_second_without_loss(simavr_built, baud):
    r = stream_set_duties(300, 1000.0, baud)
    assert r.frames_received == r.frames_fed == 300
    assert r.acks == 300 and r.acked_in_order, f"{r.acks} acks of 300"
    assert r.naks == {}
    assert r.telemetry is not None and r.telemetry.overruns == 0 and r.telemetry.tx_dropped == 0
    assert r.telemetry.faults == 0  # the stream fed the watchdog all along
    # Each frame's duties reached the PWM registers well inside its 1 ms slot.
    assert len(r.frame_to_ocr_cycles) == 300 and max(r.frame_to_ocr_cycles) < CPU_HZ // 2000


def test_continuous_garbage_at_1_mbaud_is_drained_without_overrun(simavr_built):
    garbage = garbage_stream(20000)  # 0.2 s back to back
    ok, _ = set_duties_stream(1, first_seq=1)
    r = run_stream(garbage + b"\x00" + ok, 1000000, 0.0, 280.0, frames_fed=1)
    t = r.telemetry
    assert t is not None and t.overruns == 0, f"overruns {t.overruns if t else None}"
    assert t.framing_errors + t.crc_errors > 50  # the garbage was seen and dropped ...
    assert r.acks == 1  # ... and the valid frame after it was applied


def test_a_replayed_set_duties_is_refused_and_counted(simavr_built):
    frames, _ = set_duties_stream(5, first_seq=10)
    first = frames[: frames.index(b"\x00") + 1]  # seq 10 again, after 14 was applied
    r = run_stream(frames + first, 1000000, 1000.0, 60.0, frames_fed=6)
    assert r.acks == 5 and r.naks == {int(proto.NakCode.STALE_SEQ): 1}
    assert r.telemetry is not None and r.telemetry.stale_commands == 1


@pytest.mark.parametrize("timeout_ms", [10, 100])
def test_hung_main_loop_cuts_the_coils_within_the_timeout(simavr_built, tmp_path, timeout_ms):
    """The main loop spins forever (interrupts on) at 150 ms while commands keep coming: the
    PWM timer's interrupt switches the coils off within the watchdog timeout + 2 ms of the
    last command the loop applied (for long timeouts its 20 ms loop-hang check comes first)."""
    r = hung_loop_cutoff(timeout_ms, work=tmp_path)
    assert r.coils_off_ms <= min(timeout_ms, 20) + 2.0, f"coils off {r.coils_off_ms:.2f} ms after the last command"
    if timeout_ms == 10:
        assert r.coils_off_ms >= timeout_ms - 1.0  # the cut-off, not something earlier
    assert r.reset_after_hang_ms is not None, "the hardware watchdog did not reset the hung board"


def test_reset_cause_survives_the_stock_bootloader(simavr_built, tmp_path):
    """Debian's stk500v2 image runs first at every reset and clears MCUSR: the RAM marker still
    tells power-on from watchdog. Also measures the recovery time after the watchdog reset."""
    if not STOCK_MEGA_BOOTLOADER.exists():
        pytest.skip(f"{STOCK_MEGA_BOOTLOADER} missing (Debian package arduino-core-avr)")
    r = bootloader_watchdog_reset(work=tmp_path)
    assert r.reset_causes == [proto.ResetCause.POWER_ON, proto.ResetCause.WATCHDOG]
    # The stock image jumps to "address 0" through EIND and runs into erased flash, then waits
    # out its own timeout: ~0.84 s (README: Optiboot for the Mega avoids it).
    assert 500 < r.recovery_ms < 1200, f"recovery {r.recovery_ms:.1f} ms"


def test_a_baud_rate_more_than_1_percent_off_does_not_compile(tmp_path):
    """230400 at 16 MHz runs at 222222 (-3.5 %): the build refuses it; 500000 is exact."""
    obj = "fw/board/serial0.o"
    bad = subprocess.run(["make", "-C", str(ROOT / "firmware"), f"BUILD={tmp_path}", "PENTABOT_BAUD=230400",
                          str(tmp_path / "avr-230400" / obj)], capture_output=True, text=True)
    assert bad.returncode != 0 and "more than 1 % off" in bad.stdout + bad.stderr
    good = subprocess.run(["make", "-C", str(ROOT / "firmware"), f"BUILD={tmp_path}", "PENTABOT_BAUD=500000",
                           str(tmp_path / "avr-500000" / obj)], capture_output=True, text=True)
    assert good.returncode == 0, good.stdout[-2000:] + good.stderr[-2000:]
