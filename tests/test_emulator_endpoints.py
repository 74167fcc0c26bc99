"""The emulator's side channels hold up (issue 12 items 5, 6, 9, 12, 14; issue 10 item 3): the
duty log has a row for every applied change, --link/--control never delete a file that is not
theirs, the control socket bounds an unterminated line, SIGTERM leaves a coils-off last row,
an over-long socket path gets a clear message, and an idle emulator sleeps (also when its host
does not read its replies)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import time
from pathlib import Path

import pytest
import serial

from pentabot import protocol as p
from pentabot.firmware.build import emulator_binary
from pentabot.firmware.emulator import EmulatorProcess


@pytest.fixture(scope="module", autouse=True)
def _built(build_target):
    build_target("native")


def start(*args: str) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([str(emulator_binary()), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None
    return proc, proc.stdout.readline().decode().strip()


def stop(proc: subprocess.Popen, sig: int = signal.SIGTERM) -> str:
    proc.send_signal(sig)
    _out, err = proc.communicate(timeout=5)
    return err.decode()


def log_rows(path) -> list[list[int]]:
    return [[int(v) for v in line.split(",")[1:]] for line in path.read_text().splitlines()[1:]]


def test_duty_log_has_a_row_for_every_applied_change(tmp_path):
    log = tmp_path / "duty.csv"
    proc, port = start("--duty-log", str(log))
    try:
        with serial.Serial(port, 115200, timeout=0.05) as ser:
            sent = [(9 * i + 1, -i, 0, 0, 0) for i in range(1, 201)]
            ser.write(b"".join(p.encode(p.SetDuties(duties=d), i & 0xFF) for i, d in enumerate(sent, 1)))  # one write
            deadline = time.monotonic() + 5
            while len(log_rows(log)) < 201 and time.monotonic() < deadline:
                time.sleep(0.02)
    finally:
        stop(proc)
    rows = log_rows(log)
    assert [tuple(r[:5]) for r in rows[1:201]] == sent  # row 0: the boot state (all off)


def test_sigterm_leaves_a_coils_off_last_row(tmp_path):
    log = tmp_path / "duty.csv"
    proc, port = start("--duty-log", str(log))
    with serial.Serial(port, 115200, timeout=0.05) as ser:
        ser.write(p.encode(p.Configure(watchdog_timeout_ms=2000, telemetry_period_ms=0, duty_limit=2000), 1))
        ser.write(p.encode(p.SetDuties(duties=(1500, -700, 0, 0, 3)), 2))
        deadline = time.monotonic() + 3
        while not any(r[0] == 1500 for r in log_rows(log)) and time.monotonic() < deadline:
            time.sleep(0.02)
        err = stop(proc)
    assert "coils off" in err
    rows = log_rows(log)
    assert rows[-2][:5] == [1500, -700, 0, 0, 3] and rows[-1][:5] == [0, 0, 0, 0, 0]


@pytest.mark.parametrize("option", ["--link", "--control"])
def test_an_existing_regular_file_is_never_deleted(tmp_path, option):
    victim = tmp_path / "precious.txt"
    victim.write_text("keep me")
    proc = subprocess.run([str(emulator_binary()), option, str(victim)], capture_output=True, text=True, timeout=10)
    assert proc.returncode == 2
    assert victim.read_text() == "keep me"
    assert f"{option} {victim} exists and is not a" in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_a_stale_link_from_an_earlier_emulator_is_replaced(tmp_path):
    link = tmp_path / "ttyPENTABOT"
    os.symlink("/dev/pts/nonexistent", link)
    proc, port = start("--link", str(link))
    try:
        assert os.readlink(link) == port
    finally:
        stop(proc)
    assert not link.exists() and not link.is_symlink()


def test_a_control_path_too_long_for_a_socket_gets_a_clear_message(tmp_path):
    path = tmp_path / ("x" * 120)
    proc = subprocess.run([str(emulator_binary()), "--control", str(path)], capture_output=True, text=True, timeout=10)
    assert proc.returncode == 2
    assert "a UNIX socket name allows at most 107" in proc.stderr and "Success" not in proc.stderr


def test_an_unterminated_control_line_is_bounded_and_not_rescanned():
    with EmulatorProcess() as emu:
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        sock.connect(str(emu._control_path))
        sock.settimeout(5)
        t0 = time.monotonic()
        hung_up = False
        try:
            for _ in range(64):  # 4 MB without a newline (the old code took ~100 s for 32 MB)
                sock.sendall(b"x" * 65536)
        except (BrokenPipeError, ConnectionResetError):
            hung_up = True  # the emulator hung up on the over-long line, as it should
        try:
            reply = sock.recv(256)
            hung_up = hung_up or reply in (b"", b"error line too long\n")
        except ConnectionResetError:
            hung_up = True
        except TimeoutError:
            pass  # still waiting for a newline: the buffer is not bounded
        sock.close()
        assert hung_up, "the emulator kept buffering a line without a newline"
        assert time.monotonic() - t0 < 5
        _t, counts, faults = emu.applied_counts()  # the emulator still answers, nothing latched
        assert faults == 0 and not counts.any()


def _cpu_share(pid: int, seconds: float) -> float:
    """The share of one core that process `pid` used over the next `seconds` (user + system, /proc)."""
    ticks = os.sysconf("SC_CLK_TCK")

    def cpu_s() -> float:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / ticks

    c0, t0 = cpu_s(), time.monotonic()
    time.sleep(seconds)
    return (cpu_s() - c0) / (time.monotonic() - t0)


def test_an_idle_emulator_sleeps(tmp_path):
    proc, _port = start("--duty-log", str(tmp_path / "d.csv"))
    try:
        time.sleep(0.3)
        share = _cpu_share(proc.pid, 2.0)
    finally:
        stop(proc)
    assert share < 0.01, f"idle emulator used {100 * share:.1f} % of a core"


def test_an_emulator_whose_host_does_not_read_sleeps(tmp_path):
    """Replies the pty cannot take (the host's reader stalled, its buffer full) wait for the pty
    to drain: the emulator must not spin on them (at SCHED_FIFO, in `pentabot hil`, a spinning
    board starved the simulated world on its CPU)."""
    import tty

    proc, port = start("--baud", "1000000", "--duty-log", str(tmp_path / "d.csv"))
    fd = os.open(port, os.O_RDWR | os.O_NOCTTY)
    try:
        tty.setraw(fd)
        for i in range(3000):   # ~180 KB of telemetry asked for, none of it read
            os.write(fd, p.encode(p.RequestTelemetry(), i & 0xFF))
            time.sleep(0.0002)
        time.sleep(1.0)          # the paced replies run into the full pty
        share = _cpu_share(proc.pid, 2.0)
        os.set_blocking(fd, False)
        got = os.read(fd, 65536)   # it still answers once the host reads
        assert got
    finally:
        os.close(fd)
        stop(proc)
    assert share < 0.01, f"an emulator whose host does not read used {100 * share:.1f} % of a core"
