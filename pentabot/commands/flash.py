"""`pentabot flash`: build the Arduino Mega 2560 firmware and upload it over the board's USB port.

Uploads with avrdude (the Mega's stk500v2 bootloader: `-c wiring`) using the image that
`make -C firmware avr` builds, or, where avrdude is missing and PlatformIO is installed, with
`pio run -e megaatmega2560 -t upload`. Says exactly what is missing when neither is.
"""

from __future__ import annotations

import argparse

from pentabot import cli_args as ca
from pathlib import Path

from pentabot.source_tree import build_dir

DEFAULT_HEX = build_dir() / "avr" / "pentabot.hex"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options: the port, the image, the bootloader's baud rate, the upload tool."""
    parser.add_argument("--port", required=True, type=ca.SERIAL_PORT,
                        help="the board's serial port, e.g. /dev/ttyACM0, or auto (found by its USB id)")
    parser.add_argument("--hex", default=None, metavar="PATH", type=ca.input_file("HEX image", text=True),
                        help=f"upload this Intel HEX image instead of building (default: build {DEFAULT_HEX})")
    parser.add_argument("--baud", type=ca.BAUD, default=115200,
                        help="baud rate of the bootloader (default 115200, the Mega 2560's)")
    parser.add_argument("--tool", choices=("auto", "avrdude", "pio"), default="auto",
                        help="upload tool (default auto: avrdude, else PlatformIO)")
    parser.add_argument("--no-build", action="store_true", help="do not run `make -C firmware avr` first")
    parser.add_argument("--dry-run", action="store_true", help="print the commands instead of running them")


def _port_problem(port: str) -> str | None:
    """Why `port` cannot be a serial port here, or None if it exists."""
    import os

    if os.path.exists(port) or port.startswith(("socket://", "rfc2217://", "loop://")):
        return None
    try:
        from serial.tools import list_ports

        found = sorted(p.device for p in list_ports.comports())
    except Exception:  # listing is a courtesy; never let it hide the real message
        found = []
    hint = f"ports found: {', '.join(found)}" if found else "no serial ports found: is the board plugged in?"
    return f"no such port {port!r} ({hint})"


def check_intel_hex(path: Path) -> None:
    """Refuse a file that is not an Intel HEX image (every record ':' + hex, checksums right,
    an end-of-file record), so nothing else is ever uploaded to the board."""
    from pentabot.config import read_text
    from pentabot.errors import UsageError

    text = read_text(path, "HEX image")
    seen_eof = False
    for n, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line:
            continue
        try:
            if not line.startswith(":") or len(line) < 11 or len(line) % 2 == 0:
                raise ValueError
            data = bytes.fromhex(line[1:])
        except ValueError:
            raise UsageError(f"{path} is not an Intel HEX image (line {n} is no ':' record)") from None
        if len(data) != data[0] + 5 or sum(data) & 0xFF:
            raise UsageError(f"{path} is not a valid Intel HEX image (line {n}: bad length or checksum)")
        seen_eof |= data[3] == 0x01
    if not seen_eof:
        raise UsageError(f"{path} is not a complete Intel HEX image (no end-of-file record)")


def _build_command() -> list[str]:
    import shutil

    from pentabot.errors import PentabotError

    from pentabot.firmware.build import make_command

    cmd = make_command("avr")
    missing = [tool for tool in ("make", "avr-g++") if shutil.which(tool) is None]
    if missing:
        raise PentabotError(
            f"cannot build the firmware: {' and '.join(missing)} not found. Install the Debian packages "
            "make gcc-avr avr-libc arduino-core-avr (scripts/install-system-deps.sh), or pass --hex PATH "
            "to upload an image built elsewhere"
        )
    return cmd


def commands(args: argparse.Namespace) -> list[list[str]]:
    """The command lines that flash the board, in order (also what --dry-run prints)."""
    import shutil

    from pentabot.errors import PentabotError, UsageError

    problem = _port_problem(args.port)
    if problem:
        raise UsageError(problem)
    avrdude = shutil.which("avrdude")
    pio = shutil.which("pio") or shutil.which("platformio")
    tool = args.tool
    if tool == "auto":
        tool = "avrdude" if avrdude else "pio" if pio else None
    if tool is None:
        raise PentabotError(
            "neither avrdude nor PlatformIO is installed: install avrdude (Debian: apt-get install avrdude) "
            "or PlatformIO (its `pio` on PATH)"
        )
    if tool == "avrdude" and not avrdude:
        raise PentabotError("avrdude not found: install it (Debian: apt-get install avrdude) or use --tool pio")
    if tool == "pio":
        if not pio:
            raise PentabotError("PlatformIO's `pio` not found on PATH: install PlatformIO or use --tool avrdude")
        if args.hex:
            raise UsageError("--hex goes with avrdude; PlatformIO builds and uploads its own image")
        from pentabot.source_tree import require_checkout

        return [
            [
                pio,
                "run",
                "-d",
                str(require_checkout("pio run")),
                "-e",
                "megaatmega2560",
                "-t",
                "upload",
                "--upload-port",
                args.port,
            ]
        ]

    cmds = []
    image = Path(args.hex) if args.hex else DEFAULT_HEX
    if args.hex:
        check_intel_hex(image)
    if args.hex is None and not args.no_build:
        cmds.append(_build_command())
    elif not image.exists() and not args.dry_run:
        raise UsageError(f"firmware image {image} not found: build it with `make -C firmware avr` or pass --hex PATH")
    cmds.append([
        avrdude, "-p", "atmega2560", "-c", "wiring", "-P", args.port, "-b", str(args.baud), "-D",
        "-U", f"flash:w:{image}:i",
    ])
    return cmds


def run(args: argparse.Namespace) -> int:
    """Build if needed, then upload; a failing step is reported with what to check."""
    from pentabot.host.port_discovery import resolve_port

    if not args.dry_run:
        args.port = resolve_port(args.port)
    import shlex
    import subprocess

    from pentabot.errors import PentabotError

    cmds = commands(args)
    if args.dry_run:
        for cmd in cmds:
            print(shlex.join(cmd))
        return 0
    for cmd in cmds:
        print(f"$ {shlex.join(cmd)}", flush=True)
        code = subprocess.call(cmd)
        if code != 0:
            name = Path(cmd[0]).name
            if name == "make":
                raise PentabotError(f"the firmware build failed (exit {code}); see the compiler output above")
            raise PentabotError(
                f"{name} failed (exit {code}): check that {args.port} is the Mega 2560 (not another board), that no "
                "other program (serial monitor, `pentabot run`) holds the port, and that the board has its bootloader"
            )
    print(f"flashed {args.port}")
    return 0
