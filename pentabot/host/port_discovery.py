"""`--port auto`: find the Arduino Mega among the serial ports by its USB vendor and product id.

The ids are those of Arduino's own boards.txt for the Mega 2560 (Arduino LLC 0x2341 and
Arduino SRL 0x2A03). Clones carry a generic USB-serial chip instead (CH340/CH341, FTDI
FT232R, Silicon Labs CP2102): such a port is taken only when no genuine Mega is present and
it is the only one, since the same chips sit in many other gadgets. The udev rule shipped in
host/99-pentabot.rules gives the board a stable /dev/pentabot; when that link exists it wins.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from pentabot.errors import PentabotError

STABLE_LINK = "/dev/pentabot"  # made by host/99-pentabot.rules

# (vid, pid) -> what it is
MEGA_IDS: dict[tuple[int, int], str] = {
    (0x2341, 0x0010): "Arduino Mega 2560",
    (0x2341, 0x0042): "Arduino Mega 2560 R3",
    (0x2341, 0x0210): "Arduino Mega 2560 (bootloader)",
    (0x2341, 0x0242): "Arduino Mega 2560 R3 (bootloader)",
    (0x2A03, 0x0010): "Arduino Mega 2560 (arduino.org)",
    (0x2A03, 0x0042): "Arduino Mega 2560 R3 (arduino.org)",
}
CLONE_IDS: dict[tuple[int, int], str] = {
    (0x1A86, 0x7523): "CH340 USB-serial (Mega clone)",
    (0x1A86, 0x5523): "CH341 USB-serial (Mega clone)",
    (0x0403, 0x6001): "FTDI FT232R USB-serial (Mega clone)",
    (0x10C4, 0xEA60): "CP2102 USB-serial (Mega clone)",
}


class PortDiscoveryError(PentabotError):
    """No board, or more than one, was found for --port auto."""


@dataclass(frozen=True)
class BoardPort:
    """A serial port that looks like the board: its device path, USB ids and what it is."""

    device: str
    vid: int
    pid: int
    kind: str
    serial_number: str | None = None

    @property
    def genuine(self) -> bool:
        return (self.vid, self.pid) in MEGA_IDS

    def describe(self) -> str:
        sn = f", serial {self.serial_number}" if self.serial_number else ""
        return f"{self.device} ({self.kind}, {self.vid:04x}:{self.pid:04x}{sn})"


def candidate_ports(ports: Iterable[Any] | None = None) -> list[BoardPort]:
    """The ports (pyserial ListPortInfo objects; default: this machine's) with a Mega or clone id."""
    if ports is None:
        import serial.tools.list_ports

        ports = serial.tools.list_ports.comports()
    found = []
    for p in ports:
        if p.vid is None or p.pid is None:
            continue
        key = (int(p.vid), int(p.pid))
        kind = MEGA_IDS.get(key) or CLONE_IDS.get(key)
        if kind:
            found.append(BoardPort(p.device, key[0], key[1], kind, getattr(p, "serial_number", None)))
    return sorted(found, key=lambda b: b.device)


def find_board_port(ports: Iterable[Any] | None = None, stable_link: str | None = STABLE_LINK) -> str:
    """The board's device path; raises PortDiscoveryError with what was seen and what to do."""
    if stable_link and ports is None and os.path.exists(stable_link):
        return stable_link
    found = candidate_ports(ports)
    genuine = [b for b in found if b.genuine]
    pick = genuine or found
    if len(pick) == 1:
        return pick[0].device
    if not pick:
        raise PortDiscoveryError(
            "--port auto found no Arduino Mega (USB ids 2341/2a03 or a clone's CH340/FTDI/CP2102): plug it in, "
            "check `dmesg | tail` and `ls /dev/ttyACM* /dev/ttyUSB*`, or pass --port PATH")
    listing = "; ".join(b.describe() for b in pick)
    raise PortDiscoveryError(f"--port auto found {len(pick)} candidate boards: {listing}; pass --port PATH to choose "
                             "one (or install host/99-pentabot.rules for a stable /dev/pentabot)")


def resolve_port(spec: str) -> str:
    """A --port value as given, or the discovered board for 'auto'."""
    return find_board_port() if spec == "auto" else spec
