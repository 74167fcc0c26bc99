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
    assert lines[0] == f"make -C {ROOT / 'firmware'} avr"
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
    assert "nope.hex not found" in capsys.readouterr().err


def test_says_what_is_missing_without_avrdude_or_platformio(port, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("PATH", str(tmp_path))  # an empty directory: no avrdude, no pio
    assert main(["flash", "--port", port]) == 2
    err = capsys.readouterr().err
    assert "neither avrdude nor PlatformIO" in err and "apt-get install avrdude" in err
