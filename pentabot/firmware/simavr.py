"""Runs the real AVR firmware in simavr (firmware/simavr/harness.c) behind a pseudo-terminal.

`SimavrProcess` starts the harness and exposes the pty path, which the host opens with pyserial
exactly like a board's port. The harness also writes a VCD of the PWM and direction pins, an
events log (UART bytes, PWM register writes, with cycle stamps) and a summary (loop time in
cycles); `read_events` and `frames_received` read the log back.
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from pentabot.errors import PentabotError
from pentabot.source_tree import build_dir

BUILD = build_dir()
DEFAULT_HARNESS = BUILD / "simavr" / "harness"
DEFAULT_ELF = BUILD / "avr" / "pentabot.elf"
CPU_HZ = 16_000_000
# The stock Arduino Mega 2560 bootloader as Debian's arduino-core-avr ships it.
STOCK_MEGA_BOOTLOADER = Path("/usr/share/arduino/hardware/arduino/avr/bootloaders/stk500v2/stk500boot_v2_mega2560.hex")


class SimavrError(PentabotError):
    """The simavr harness is missing, failed to start, or stopped unexpectedly."""


@dataclass(frozen=True)
class Event:
    """One line of the harness's events log: when (CPU cycle), what, and its integer arguments."""

    cycle: int
    # rx (byte received; -1 if unknown), tx (byte sent), ocr (channel, value written), tccra
    # (timer, new value), reset (MCUSR before it), hang (pc), pass (cycles of a main-loop pass
    # that began at `cycle`): see firmware/simavr/harness.c
    kind: str
    args: tuple[int, ...]

    @property
    def t_s(self) -> float:
        """Simulated time of the event in seconds."""
        return self.cycle / CPU_HZ


class SimavrProcess:
    """The harness as a child process; use as a context manager or call start()/stop().

    realtime: pace the simulation to the wall clock (the default: simavr runs a busy loop
    faster than real time, which would make the host's timeouts meaningless). It cannot make a
    slow machine faster: all measurements use the simulated-time stamps of the outputs.

    hang_at_ms / hang_pc: fault injection. At that simulated time the CPU jumps to byte
    address hang_pc (e.g. avr-libc's `_exit`: interrupts off, a jump to itself), a hung main
    loop that only the hardware watchdog can end. hang_spin: write a jump-to-itself at
    hang_pc first (e.g. `loop`), so the main loop hangs while the interrupts run on.

    bootloader: an Intel-hex bootloader (STOCK_MEGA_BOOTLOADER: Debian's stk500v2 image) run
    first at every reset, as on a Mega. log_passes_from: log a 'pass' event for every main
    loop pass of at least this many cycles.

    inject_path: bytes the harness itself feeds into the UART in simulated time (one frame
    every inject_period_us from inject_at_ms; 0 = back to back at the line rate), so rate
    and loss figures do not depend on how fast the host machine runs the simulation.

    stack_from: paint RAM from this address (avr-nm's `_end`, the end of the static
    data) up; the summary's stack_max_bytes is then the deepest the stack went.

    profile_path: count the cycles of every instruction into this file ('pc cycles' lines),
    keeping only main-loop passes of at least profile_min_pass cycles; see
    `profile_by_function`.

    log_isrs: an 'isr VECTOR CYCLES' event for every interrupt (the summary always has the
    totals per vector, and the cycles asleep and awake). duty_log_path: the applied duties,
    decoded from the registers, on every change, in the emulator's --duty-log format (see
    `read_duty_log`).
    """

    def __init__(
        self,
        elf: str | Path | None = None,
        *,
        harness: str | Path | None = None,
        vcd_path: str | Path | None = None,
        events_path: str | Path | None = None,
        summary_path: str | Path | None = None,
        log_path: str | Path | None = None,
        duration_ms: float | None = None,
        realtime: bool = True,
        hang_at_ms: float | None = None,
        hang_pc: int | None = None,
        hang_spin: bool = False,
        bootloader: str | Path | None = None,
        log_passes_from: int | None = None,
        inject_path: str | Path | None = None,
        inject_period_us: float = 0.0,
        inject_at_ms: float = 10.0,
        stack_from: int | None = None,
        profile_path: str | Path | None = None,
        profile_min_pass: int = 0,
        log_isrs: bool = False,
        duty_log_path: str | Path | None = None,
    ) -> None:
        self.elf = Path(elf) if elf else DEFAULT_ELF
        self.harness = Path(harness) if harness else DEFAULT_HARNESS
        self.vcd_path = Path(vcd_path) if vcd_path else None
        self.events_path = Path(events_path) if events_path else None
        self.summary_path = Path(summary_path) if summary_path else None
        self.log_path = Path(log_path) if log_path else None
        self.duration_ms = duration_ms
        self.realtime = realtime
        if (hang_at_ms is None) != (hang_pc is None):
            raise ValueError("hang_at_ms and hang_pc go together")
        self.hang_at_ms = hang_at_ms
        self.hang_pc = hang_pc
        self.hang_spin = hang_spin
        self.bootloader = Path(bootloader) if bootloader else None
        self.log_passes_from = log_passes_from
        self.inject_path = Path(inject_path) if inject_path else None
        self.inject_period_us = float(inject_period_us)
        self.inject_at_ms = float(inject_at_ms)
        self.stack_from = stack_from
        self.profile_path = Path(profile_path) if profile_path else None
        self.profile_min_pass = int(profile_min_pass)
        self.log_isrs = log_isrs
        self.duty_log_path = Path(duty_log_path) if duty_log_path else None
        self.port: str | None = None
        self._proc: subprocess.Popen | None = None
        self._log: IO[str] | None = None  # the harness's stderr, when log_path is given

    def command(self) -> list[str]:
        """The harness command line this object runs."""
        cmd = [str(self.harness)]
        if self.vcd_path:
            cmd += ["--vcd", str(self.vcd_path)]
        if self.events_path:
            cmd += ["--events", str(self.events_path)]
        if self.summary_path:
            cmd += ["--summary", str(self.summary_path)]
        if self.duration_ms:
            cmd += ["--duration-ms", f"{self.duration_ms:g}"]
        if not self.realtime:
            cmd.append("--no-realtime")
        if self.hang_at_ms is not None and self.hang_pc is not None:  # given together (checked above)
            cmd += ["--hang-at-ms", f"{self.hang_at_ms:g}", "--hang-pc", hex(self.hang_pc)]
            if self.hang_spin:
                cmd.append("--hang-spin")
        if self.bootloader:
            cmd += ["--bootloader", str(self.bootloader)]
        if self.log_passes_from is not None:
            cmd += ["--log-passes", str(int(self.log_passes_from))]
        if self.inject_path:
            cmd += ["--inject", str(self.inject_path), "--inject-period-us", f"{self.inject_period_us:g}",
                    "--inject-at-ms", f"{self.inject_at_ms:g}"]
        if self.stack_from is not None:
            cmd += ["--stack-from", hex(self.stack_from)]
        if self.profile_path:
            cmd += ["--profile", str(self.profile_path), "--profile-min-pass", str(self.profile_min_pass)]
        if self.log_isrs:
            cmd.append("--log-isrs")
        if self.duty_log_path:
            cmd += ["--duty-log", str(self.duty_log_path)]
        cmd.append(str(self.elf))
        return cmd

    def start(self, timeout_s: float = 10.0) -> str:
        """Start the harness; return the pty path once it is ready to be opened."""
        if not self.harness.exists():
            raise SimavrError(f"simavr harness not found at {self.harness}: build it with `make -C firmware simavr`")
        if not self.elf.exists():
            raise SimavrError(f"firmware image not found at {self.elf}: build it with `make -C firmware avr`")
        # held open for the harness's lifetime and closed in stop()
        self._log = open(self.log_path, "w") if self.log_path else None  # noqa: SIM115
        stderr = self._log if self._log is not None else subprocess.DEVNULL
        self._proc = subprocess.Popen(self.command(), stdout=subprocess.PIPE, stderr=stderr)
        assert self._proc.stdout is not None
        # The first stdout line is the pty path; nothing else is ever written to stdout.
        fd = self._proc.stdout.fileno()
        deadline = time.monotonic() + timeout_s
        buf = b""
        while b"\n" not in buf and time.monotonic() < deadline:
            ready, _, _ = select.select([fd], [], [], 0.05)
            if ready:
                chunk = os.read(fd, 256)
                if not chunk:
                    break  # the harness exited
                buf += chunk
        line = buf.decode(errors="replace").split("\n", 1)[0]
        path = line.strip()
        if not path.startswith("/dev/"):
            code = self._proc.poll()
            self.stop()
            raise SimavrError(
                f"the simavr harness did not report a pty (exit code {code}, first line {path!r}); "
                f"see {self.log_path or 'its stderr (pass log_path)'}"
            )
        self.port = path
        return path

    def alive(self) -> bool:
        """True while the harness runs."""
        return self._proc is not None and self._proc.poll() is None

    def wait(self, timeout_s: float) -> int:
        """Wait for the harness to end by itself (--duration-ms); return its exit code."""
        if self._proc is None:
            raise SimavrError("the harness was never started")
        try:
            return self._proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            raise SimavrError(f"the simavr harness did not finish within {timeout_s} s") from None

    def stop(self, timeout_s: float = 5.0) -> dict | None:
        """Stop the harness (SIGTERM: it closes the VCD and writes the summary); return the summary."""
        proc, self._proc = self._proc, None
        if proc is not None:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
                try:
                    proc.wait(timeout=timeout_s)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            if proc.stdout:
                proc.stdout.close()
        if self._log is not None:
            self._log.close()
        self._log = None
        return self.summary()

    def summary(self) -> dict | None:
        """The harness's summary (cycles, loop passes, worst pass in cycles), once it has stopped."""
        if self.summary_path and self.summary_path.exists():
            return json.loads(self.summary_path.read_text())
        return None

    def __enter__(self) -> SimavrProcess:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def duty_log_epoch_s(path: str | Path, timeout_s: float = 10.0) -> float:
    """CLOCK_MONOTONIC (time.monotonic()) at t_s = 0 of a harness --duty-log, from its first
    line; waits for the harness to write it."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if Path(path).exists():
            first = Path(path).read_text().split("\n", 1)[0].split()
            if len(first) == 3 and first[1] == "epoch_monotonic_ns":
                return int(first[2]) * 1e-9
        time.sleep(0.01)
    raise SimavrError(f"the simavr harness wrote no epoch line to {path} within {timeout_s:g} s")


def read_duty_log(path: str | Path) -> tuple[list[float], list[tuple[int, ...]]]:
    """Every change in a --duty-log: times (s from the epoch) and signed counts of the 5 channels."""
    times, counts = [], []
    for line in Path(path).read_text().splitlines():
        parts = line.split(",")
        if len(parts) == 7 and parts[0][:1].isdigit():
            times.append(float(parts[0]))
            counts.append(tuple(int(p) for p in parts[1:6]))
    return times, counts


def elf_symbol(elf: str | Path, name: str) -> int:
    """Address of symbol `name` in an AVR ELF image (avr-nm), e.g. `_exit` or `__heap_start`."""
    try:
        out = subprocess.run(["avr-nm", str(elf)], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as exc:
        raise SimavrError(f"avr-nm could not read {elf}: {exc} (install binutils-avr)") from None
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[2] == name:
            addr = int(parts[0], 16)
            return addr - 0x800000 if addr >= 0x800000 else addr  # data addresses carry 0x800000
    raise SimavrError(f"symbol {name} not found in {elf}")


def profile_by_function(profile_path: str | Path, elf: str | Path) -> list[tuple[str, float]]:
    """The harness's per-instruction cycle counts summed per function (avr-nm -S), as (name,
    share of the profiled cycles), largest first."""
    import bisect

    try:
        out = subprocess.run(["avr-nm", "-C", "-n", "-S", str(elf)], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as exc:
        raise SimavrError(f"avr-nm could not read {elf}: {exc} (install binutils-avr)") from None
    funcs = []
    for line in out.splitlines():
        parts = line.split(None, 3)
        if len(parts) == 4 and parts[2] in "tTwW":
            funcs.append((int(parts[0], 16), int(parts[1], 16), parts[3]))
    funcs.sort()
    starts = [f[0] for f in funcs]
    totals: dict[str, int] = {}
    n = 0
    for line in Path(profile_path).read_text().splitlines():
        if not line or line.startswith("#"):
            continue
        pc_text, count_text = line.split()
        pc, count = int(pc_text, 16), int(count_text)
        i = bisect.bisect_right(starts, pc) - 1
        name = funcs[i][2] if i >= 0 and pc < funcs[i][0] + max(funcs[i][1], 2) else f"0x{pc:05x}"
        totals[name] = totals.get(name, 0) + count
        n += count
    return sorted(((k, v / n) for k, v in totals.items()), key=lambda kv: -kv[1]) if n else []


def read_events(path: str | Path) -> list[Event]:
    """Parse the harness's events log ('cycle kind args...' per line, '#' comments)."""
    events = []
    for line in Path(path).read_text().splitlines():
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        events.append(Event(int(parts[0]), parts[1], tuple(int(p) for p in parts[2:])))
    return events


def frames_received(events: list[Event]) -> list[tuple[int, int, object]]:
    """Frames the AVR received, decoded from the rx bytes: (cycle of the last byte, seq, message).

    The cycle is when the frame's 0x00 delimiter finished arriving at the UART, the moment from
    which the firmware's reaction time is counted.
    """
    from pentabot.protocol import FrameDecoder

    decoder = FrameDecoder()
    out = []
    for ev in events:
        if ev.kind != "rx" or ev.args[0] < 0:
            continue
        for seq, msg in decoder.feed(bytes([ev.args[0]])):
            out.append((ev.cycle, seq, msg))
    return out
