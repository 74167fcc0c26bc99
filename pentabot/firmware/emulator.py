"""Run the firmware emulator (the portable core behind a pty) as a child process and query it.

    with EmulatorProcess(baud=115200) as emu:
        link = BoardLink(emu.port)          # opened with pyserial exactly like a board
        t_s, duty = emu.applied_duties()    # what the emulated coils are driven with now

The emulator binary is built with `make -C firmware native` when it is missing.
"""

from __future__ import annotations

import contextlib
import os
import select
import socket
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from pentabot.errors import PentabotError
from pentabot.firmware.build import emulator_binary

from pentabot.protocol import PWM_TOP  # duty = counts / PWM_TOP

TMP_PREFIX = "pentabot-emu-"


class EmulatorError(PentabotError):
    """The emulator could not be built, started or queried."""


@dataclass(frozen=True)
class EmulatorOptions:
    """Pacing and fault injection of the emulated board: the one list of the emulator's settings.

    Validated on construction (EmulatorError naming the bad setting); `argv()` gives the
    emulator binary's command-line options for them.
    """

    baud: int = 0                           # pace bytes at this baud rate (0 = unpaced)
    drop_rate: float = 0.0                  # drop each received byte with this probability
    corrupt_rate: float = 0.0               # flip one bit of each received byte with this probability
    seed: int = 0                           # of the fault injection
    stall_ms: int = 0                       # length of the one main-loop stall ...
    stall_at_ms: int | None = None          # ... this long after start (None: no stall)
    hw_watchdog_ms: int = 0                 # emulate the AVR watchdog: reset after a loop pass this long
    report_spec: tuple[int, int, int] | None = None  # answer identify as (major, minor, spec hash)

    def __post_init__(self) -> None:
        if self.baud < 0:
            raise EmulatorError(f"baud must be >= 0 (0 = unpaced), got {self.baud}")
        for name, rate in (("drop_rate", self.drop_rate), ("corrupt_rate", self.corrupt_rate)):
            if not 0.0 <= rate <= 1.0:
                raise EmulatorError(f"{name} must be in [0, 1], got {rate}")
        if min(self.stall_ms, self.stall_at_ms or 0, self.hw_watchdog_ms, self.seed) < 0:
            raise EmulatorError("stall_ms, stall_at_ms, hw_watchdog_ms and seed must be >= 0")
        if self.report_spec is not None:
            major, minor, spec_hash = (int(v) for v in self.report_spec)
            if not (0 <= major <= 255 and 0 <= minor <= 255 and 0 <= spec_hash <= 0xFFFFFFFF):
                raise EmulatorError(f"report_spec must be (major u8, minor u8, spec_hash u32), got {self.report_spec}")

    def argv(
        self,
        duty_log: str | os.PathLike[str] | None = None,
        control: str | os.PathLike[str] | None = None,
        link: str | os.PathLike[str] | None = None,
    ) -> list[str]:
        """The emulator's command-line options, plus its side-channel paths (duty CSV, control socket, pty link)."""
        args = ["--baud", str(int(self.baud)), "--seed", str(int(self.seed))]
        if self.drop_rate:
            args += ["--drop-rate", repr(float(self.drop_rate))]
        if self.corrupt_rate:
            args += ["--corrupt-rate", repr(float(self.corrupt_rate))]
        if self.stall_at_ms is not None and self.stall_ms:
            args += ["--stall-at-ms", str(int(self.stall_at_ms)), "--stall-ms", str(int(self.stall_ms))]
        if self.hw_watchdog_ms:
            args += ["--hw-watchdog-ms", str(int(self.hw_watchdog_ms))]
        for flag, path in (("--duty-log", duty_log), ("--control", control), ("--link", link)):
            if path is not None:
                args += [flag, str(path)]
        if self.report_spec is not None:
            major, minor, spec_hash = (int(v) for v in self.report_spec)
            args += ["--report-spec", f"{major}.{minor}:{spec_hash:x}"]
        return args


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def sweep_stale_folders(tmp_root: str | os.PathLike[str] | None = None) -> list[Path]:
    """Remove the temporary folders of emulators whose owner died without cleaning up (kill -9).

    Each folder is named pentabot-emu-<owner pid>-<random>; one whose owner is gone is
    removed. Returns the folders removed.
    """
    import shutil

    root = Path(tmp_root or tempfile.gettempdir())
    removed = []
    for d in root.glob(f"{TMP_PREFIX}*-*"):
        owner = d.name[len(TMP_PREFIX):].split("-", 1)[0]
        if not owner.isdigit() or not d.is_dir() or _pid_alive(int(owner)):
            continue
        shutil.rmtree(d, ignore_errors=True)
        removed.append(d)
    return removed


def _die_with_parent() -> None:  # pragma: no cover - runs in the child between fork and exec
    """Linux: the emulator gets SIGTERM (coils off) when its owner dies, even by kill -9."""
    try:
        import ctypes
        import signal

        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG
    except Exception:
        pass


class EmulatorProcess:
    """The emulated board as a context manager: `.port` is its pty path, opened like a board.

    `hw_watchdog_ms` emulates the AVR watchdog (a loop pass that long resets the core, which
    then reports reset_cause watchdog); `report_spec=(major, minor, hash)` makes it answer
    identify like firmware built from another spec (to test the host's refusal).
    Side channel: `.applied_duties()` -> (emulator time in s, duty (5,) in [-1, 1]) for the
    simulator, `.duty_history()` -> every change of applied duty, `.stall(ms)` hangs the
    emulated main loop (the watchdog then trips).
    """

    def __init__(
        self, options: EmulatorOptions | None = None, *, start_timeout_s: float = 10.0,
        tmp_root: str | os.PathLike[str] | None = None, **settings: Any
    ) -> None:
        """`settings` are EmulatorOptions fields (EmulatorProcess(baud=115200)); or pass `options`.
        `tmp_root`: where its folder (duty log, control socket) goes, default the temp folder
        (`pentabot hil` puts it in /dev/shm: a duty log on a busy disk can stall a reader)."""
        if options is not None and settings:
            raise EmulatorError("give either an EmulatorOptions or its settings, not both")
        self.options = options if options is not None else EmulatorOptions(**settings)  # validates now
        self._start_timeout_s = start_timeout_s
        self._tmp_root = None if tmp_root is None else str(tmp_root)
        self._proc: subprocess.Popen[bytes] | None = None
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        self._sock: socket.socket | None = None
        self.port: str = ""
        self.duty_log_path: Path | None = None

    # -- lifecycle ------------------------------------------------------------------
    def start(self) -> EmulatorProcess:
        """Build if needed, start the emulator and wait for its pty path."""
        if self._proc is not None:
            return self
        binary = emulator_binary()
        sweep_stale_folders(self._tmp_root)
        self._tmp = tempfile.TemporaryDirectory(prefix=f"{TMP_PREFIX}{os.getpid()}-", dir=self._tmp_root)
        tmp = Path(self._tmp.name)
        self.duty_log_path = tmp / "duty.csv"
        self._control_path = tmp / "control.sock"
        argv = [str(binary), *self.options.argv(duty_log=self.duty_log_path, control=self._control_path)]
        self._proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      preexec_fn=_die_with_parent if os.name == "posix" else None)
        assert self._proc.stdout is not None
        ready, _, _ = select.select([self._proc.stdout], [], [], self._start_timeout_s)
        line = self._proc.stdout.readline().decode(errors="replace").strip() if ready else ""
        if not line.startswith("/dev/"):
            err = self._stderr_tail()
            self.stop()
            raise EmulatorError(f"the emulator did not report its pty within {self._start_timeout_s} s: {line!r} {err}")
        self.port = line
        return self

    def stop(self) -> None:
        """Stop the emulator (coils off on exit) and remove its temporary files."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        if self._proc is not None:
            if self._proc.poll() is None:
                self._proc.terminate()
                try:
                    self._proc.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    self._proc.kill()
                    self._proc.wait()
            for stream in (self._proc.stdout, self._proc.stderr):
                if stream is not None:
                    stream.close()
            self._proc = None
        if self._tmp is not None:
            self._history_cache = self._read_history()  # keep the record after the files go
            self._tmp.cleanup()
            self._tmp = None

    @property
    def pid(self) -> int | None:
        """The emulator's process id while it runs, else None (to place it on other CPUs)."""
        return None if self._proc is None else self._proc.pid

    @property
    def running(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def __enter__(self) -> EmulatorProcess:
        return self.start()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        died = self._proc is not None and self._proc.poll() is not None
        detail = f"exit status {self._proc.returncode}: {self._stderr_tail()}" if died and self._proc else ""
        self.stop()
        if exc is not None and died:  # say why the port went away, not just that it did
            raise EmulatorError(f"the emulator exited while in use ({detail.strip()})") from exc

    def __del__(self) -> None:  # a forgotten emulator must not outlive its owner
        with contextlib.suppress(Exception):
            self.stop()

    # -- side channel ---------------------------------------------------------------
    def _request(self, line: str) -> str:
        if not self.running:
            raise EmulatorError("the emulator is not running")
        if self._sock is None:
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
            self._sock.settimeout(2.0)
            self._sock.connect(str(self._control_path))
            self._buf = b""
        self._sock.sendall(line.encode() + b"\n")
        while b"\n" not in self._buf:
            chunk = self._sock.recv(256)
            if not chunk:
                raise EmulatorError("the emulator closed its control socket")
            self._buf += chunk
        reply, self._buf = self._buf.split(b"\n", 1)
        return reply.decode()

    def applied_counts(self) -> tuple[float, np.ndarray, int]:
        """(emulator time in s, applied duty per channel in signed PWM counts (5,), fault bits)."""
        parts = self._request("duties").split()
        if len(parts) != 7:
            raise EmulatorError(f"unexpected reply from the emulator: {' '.join(parts)!r}")
        return int(parts[0]) * 1e-6, np.array([int(p) for p in parts[1:6]], dtype=np.int16), int(parts[6])

    def applied_duties(self) -> tuple[float, np.ndarray]:
        """(emulator time in s, applied duty per channel in [-1, 1], shape (5,))."""
        t_s, counts, _ = self.applied_counts()
        return t_s, counts.astype(np.float64) / PWM_TOP

    def epoch_monotonic_s(self) -> float:
        """time.monotonic() at emulator time 0: emulator t_s + this = the host's monotonic clock."""
        return int(self._request("epoch")) * 1e-9

    def stall(self, ms: int) -> None:
        """Hang the emulated main loop for `ms` milliseconds (from its next pass)."""
        if ms < 0:
            raise EmulatorError(f"stall must be >= 0 ms, got {ms}")
        if self._request(f"stall {int(ms)}") != "ok":
            raise EmulatorError("the emulator refused the stall request")

    def _read_history(self) -> tuple[np.ndarray, np.ndarray]:
        if self.duty_log_path is None or not self.duty_log_path.exists():
            return np.zeros(0), np.zeros((0, 5))
        rows = [line.split(",") for line in self.duty_log_path.read_text().splitlines()[1:] if line.count(",") == 6]
        if not rows:
            return np.zeros(0), np.zeros((0, 5))
        data = np.array(rows, dtype=np.float64)
        return data[:, 0], data[:, 1:6] / PWM_TOP

    def duty_history(self) -> tuple[np.ndarray, np.ndarray]:
        """Every change of applied duty so far: times (N,) in s and duties (N, 5) in [-1, 1]."""
        if self._tmp is None:
            return getattr(self, "_history_cache", (np.zeros(0), np.zeros((0, 5))))
        return self._read_history()

    def _stderr_tail(self) -> str:
        if self._proc is None or self._proc.stderr is None or self._proc.poll() is None:
            return ""
        return self._proc.stderr.read().decode(errors="replace")[-1000:]
