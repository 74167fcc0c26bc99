"""`pentabot flash`: the exact avrdude command for the Mega 2560's bootloader, and clear errors for
a missing port, a missing image and missing tools."""

from __future__ import annotations

import os
import pty
import shutil

import pytest

from pentabot.cli import main

from conftest import ROOT


@pytest.fixture
def port():
    """A real serial-like device node (a pty), which is all the port check needs."""
    master, slave = pty.openpty()
    yield os.ttyname(slave)
    os.close(master)
    os.close(slave)


def test_dry_run_prints_build_then_avrdude_upload(port, capsys):
    if shutil.which("avrdude") is None:
        pytest.fail("avrdude not found: run `make system-deps` (installs the Debian packages)")
    assert main(["flash", "--port", port, "--dry-run"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0] == f"make -C {ROOT / 'firmware'} BUILD={ROOT / 'build'} avr"
    hex_path = ROOT / "build" / "avr" / "pentabot.hex"
    assert lines[1].split()[1:] == [
        "-p", "atmega2560", "-c", "wiring", "-P", port, "-b", "115200", "-D", "-U", f"flash:w:{hex_path}:i",
    ]


def test_given_hex_and_baud_are_used_without_building(port, tmp_path, capsys):
    image = tmp_path / "other.hex"
    image.write_text(":00000001FF\n")
    assert main(["flash", "--port", port, "--hex", str(image), "--baud", "57600", "--dry-run"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and f"flash:w:{image}:i" in out[0] and "-b 57600" in out[0]


def test_missing_port_is_a_clear_error(capsys):
    assert main(["flash", "--port", "/dev/no-such-board", "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: no such port '/dev/no-such-board'")


def test_missing_image_is_a_clear_error(port, tmp_path, capsys):
    assert main(["flash", "--port", port, "--hex", str(tmp_path / "nope.hex")]) == 2
    err = capsys.readouterr().err
    assert "argument --hex" in err and "not found" in err and "nope.hex" in err


def test_says_what_is_missing_without_avrdude_or_platformio(port, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("PATH", str(tmp_path))  # an empty directory: no avrdude, no pio
    assert main(["flash", "--port", port]) == 1  # exit 1: could not do its job (a tool is missing)
    err = capsys.readouterr().err
    assert "neither avrdude nor PlatformIO" in err and "apt-get install avrdude" in err


class FakeMegaBootloader:
    """The Mega 2560's stk500v2 bootloader, as much of it as avrdude -c wiring uses, on a pty:
    it stores the pages avrdude programs and reads them back for avrdude's verify."""

    SIGNATURE = (0x1E, 0x98, 0x01)  # ATmega2560

    def __init__(self) -> None:
        import threading
        import tty

        self.master, self.slave = pty.openpty()
        tty.setraw(self.slave)
        self.port = os.ttyname(self.slave)
        self.flash = bytearray(b"\xff" * 256 * 1024)
        self.written: set[int] = set()
        self.addr_words = 0
        self._stop = False
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop = True
        self._thread.join(timeout=2)
        os.close(self.master)
        os.close(self.slave)

    def _serve(self) -> None:
        import select

        buf = b""
        while not self._stop:
            ready, _, _ = select.select([self.master], [], [], 0.05)
            if not ready:
                continue
            try:
                buf += os.read(self.master, 4096)
            except OSError:
                continue
            while True:
                start = buf.find(b"\x1b")
                if start < 0 or len(buf) - start < 6:
                    break
                buf = buf[start:]
                size = (buf[2] << 8) | buf[3]
                if len(buf) < 6 + size:
                    break
                frame, buf = buf[: 6 + size], buf[6 + size :]
                body = frame[5:-1]
                if frame[4] != 0x0E or self._xor(frame) != 0:
                    continue
                self._reply(frame[1], self._handle(body))

    @staticmethod
    def _xor(data: bytes) -> int:
        x = 0
        for b in data:
            x ^= b
        return x

    def _reply(self, seq: int, body: bytes) -> None:
        msg = bytes([0x1B, seq, len(body) >> 8, len(body) & 0xFF, 0x0E]) + body
        os.write(self.master, msg + bytes([self._xor(msg)]))

    def _handle(self, body: bytes) -> bytes:
        cmd, ok = body[0], 0x00
        if cmd == 0x01:  # sign on
            return bytes([cmd, ok, 8]) + b"AVRISP_2"
        if cmd == 0x03:  # get parameter
            return bytes([cmd, ok, {0x90: 0x0F, 0x91: 0x02, 0x92: 0x0A}.get(body[1], 0)])
        if cmd == 0x06:  # load address (words; bit 31 = extended addressing)
            self.addr_words = int.from_bytes(body[1:5], "big") & 0x7FFFFFFF
            return bytes([cmd, ok])
        if cmd == 0x13:  # program flash: n bytes at the current address
            n = (body[1] << 8) | body[2]
            data = body[10 : 10 + n]
            at = self.addr_words * 2
            self.flash[at : at + n] = data
            self.written.update(range(at, at + n))
            self.addr_words += n // 2
            return bytes([cmd, ok])
        if cmd == 0x14:  # read flash
            n = (body[1] << 8) | body[2]
            at = self.addr_words * 2
            self.addr_words += n // 2
            return bytes([cmd, ok]) + bytes(self.flash[at : at + n]) + bytes([ok])
        if cmd == 0x1B:  # read signature byte
            return bytes([cmd, ok, self.SIGNATURE[body[4] % 3], ok])
        if cmd in (0x18, 0x1A):  # read fuse / lock
            return bytes([cmd, ok, 0xFF, ok])
        if cmd == 0x1D:  # SPI multi (universal commands)
            n_rx = body[2]
            return bytes([cmd, ok]) + bytes(n_rx) + bytes([ok])
        return bytes([cmd, ok])  # enter/leave progmode, set parameter, erase, ...


def intel_hex_bytes(path) -> dict[int, int]:
    data, base = {}, 0
    for line in path.read_text().split():
        raw = bytes.fromhex(line[1:])
        n, addr, kind = raw[0], (raw[1] << 8) | raw[2], raw[3]
        if kind == 0:
            for i in range(n):
                data[base + addr + i] = raw[4 + i]
        elif kind == 2:
            base = int.from_bytes(raw[4:6], "big") << 4
        elif kind == 4:
            base = int.from_bytes(raw[4:6], "big") << 16
    return data


def test_flash_uploads_the_built_image_through_avrdude(build_target, capsys):
    """The real avrdude, driven by `pentabot flash`, writes exactly the built image and verifies it."""
    if shutil.which("avrdude") is None:
        pytest.fail("avrdude not found: run `make system-deps` (installs the Debian packages)")
    build_target("avr")
    boot = FakeMegaBootloader()
    try:
        assert main(["flash", "--port", boot.port, "--no-build"]) == 0
    finally:
        boot.close()
    assert f"flashed {boot.port}" in capsys.readouterr().out
    image = intel_hex_bytes(ROOT / "build" / "avr" / "pentabot.hex")
    assert image and all(boot.flash[a] == b for a, b in image.items())
    assert set(image) <= boot.written
