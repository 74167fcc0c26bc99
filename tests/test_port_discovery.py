"""--port auto: the Mega is found by USB id among pyserial's port descriptions; a clone's
generic chip only when it is the only candidate; none or several give one clear error."""

from __future__ import annotations

import pytest
from serial.tools.list_ports_common import ListPortInfo

from pentabot.host.port_discovery import PortDiscoveryError, candidate_ports, find_board_port


def port(device: str, vid: int | None, pid: int | None, serial: str | None = None) -> ListPortInfo:
    info = ListPortInfo(device, skip_link_detection=True)
    info.vid, info.pid, info.serial_number = vid, pid, serial
    return info


def test_a_genuine_mega_is_found_among_other_ports():
    ports = [port("/dev/ttyS0", None, None), port("/dev/ttyUSB0", 0x0403, 0x6015), port("/dev/ttyACM0", 0x2341, 0x0042)]
    assert find_board_port(ports) == "/dev/ttyACM0"


def test_a_genuine_mega_wins_over_a_clone_chip():
    ports = [port("/dev/ttyUSB0", 0x1A86, 0x7523), port("/dev/ttyACM1", 0x2A03, 0x0010)]
    assert find_board_port(ports) == "/dev/ttyACM1"


def test_a_lone_clone_chip_is_taken():
    assert find_board_port([port("/dev/ttyUSB3", 0x1A86, 0x7523)]) == "/dev/ttyUSB3"
    assert "CH340" in candidate_ports([port("/dev/ttyUSB3", 0x1A86, 0x7523)])[0].kind


def test_no_board_says_what_to_check():
    with pytest.raises(PortDiscoveryError, match="no Arduino Mega.*--port PATH"):
        find_board_port([port("/dev/ttyS0", None, None), port("/dev/ttyUSB0", 0x0403, 0x6015)])


def test_several_boards_are_listed_with_their_ids():
    ports = [port("/dev/ttyACM0", 0x2341, 0x0042, "A1"), port("/dev/ttyACM1", 0x2341, 0x0010, "B2")]
    with pytest.raises(PortDiscoveryError, match=r"2 candidate.*ttyACM0.*2341:0042.*A1.*ttyACM1.*--port PATH"):
        find_board_port(ports)


def test_udev_rule_names_every_genuine_id_and_the_stable_link():
    from pentabot.host.port_discovery import MEGA_IDS
    from pentabot.source_tree import require_checkout

    rules = (require_checkout("the udev rule") / "host" / "99-pentabot.rules").read_text()
    active = [line for line in rules.splitlines() if line and not line.startswith("#")]
    for vid, pid in MEGA_IDS:
        assert any(f'ATTRS{{idVendor}}=="{vid:04x}"' in r and f'ATTRS{{idProduct}}=="{pid:04x}"' in r
                   and 'SYMLINK+="pentabot"' in r and 'GROUP="dialout"' in r for r in active), (vid, pid)
