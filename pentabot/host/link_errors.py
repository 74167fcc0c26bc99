"""Typed errors of the host serial link, each with a message that says what to check or do."""

from __future__ import annotations

from collections.abc import Sequence

from pentabot.errors import EXIT_BOARD, EXIT_SAFE_STOP, PentabotError


class LinkError(PentabotError):
    """Base class of every failure of the link to a board (or to the emulator / simavr)."""

    exit_code = EXIT_BOARD


class NotASerialPortError(LinkError):
    """The path exists but is no serial port (a regular file, /dev/null, a folder ...)."""

    def __init__(self, port: str, what: str):
        self.port = port
        super().__init__(f"{port} is not a serial port ({what}): pass the board's port (e.g. /dev/ttyACM0) "
                         "or the /dev/pts/N that `pentabot emulate` printed")


class ProtocolMismatchError(LinkError):
    """Something answers on the port, but its frames do not follow this host's protocol spec."""

    def __init__(self, port: str, detail: str):
        self.port = port
        super().__init__(f"{port} answers, but not in this host's protocol: {detail}; its firmware was built "
                         "from another protocol spec: reflash it with `pentabot flash --port PORT` from this "
                         "checkout, or use the host that matches the firmware")


class DutyMismatchError(LinkError):
    """The board reports applied duties this host did not command (another writer, a replay, a reset)."""

    exit_code = EXIT_SAFE_STOP

    def __init__(self, port: str, detail: str):
        self.port = port
        self.detail = detail
        super().__init__(f"{port}: {detail}; coils switched off. Close any other program writing to the port "
                         "(another pentabot, a serial monitor) and check the board")


class PortNotFoundError(LinkError):
    """The serial port does not exist; the message lists the ports that do."""

    def __init__(self, port: str, available: Sequence[str]):
        self.port = port
        self.available = list(available)
        found = ", ".join(self.available) if self.available else "none"
        super().__init__(
            f"no such serial port: {port} (serial ports found: {found}); "
            "check the USB cable, or pass the path `pentabot emulate` printed"
        )


class PortBusyError(LinkError):
    """The port exists but cannot be opened (permissions, or another program holds it)."""

    def __init__(self, port: str, reason: str):
        self.port = port
        super().__init__(
            f"cannot open serial port {port}: {reason}; close other programs using it "
            "(serial monitor, another pentabot) and check that your user may open it "
            "(on Linux: member of the 'dialout' group)"
        )


class NoAnswerError(LinkError):
    """The port opened but nothing answered the identify request in time."""

    def __init__(self, port: str, timeout_s: float, baud: int, detail: str = ""):
        self.port = port
        self.timeout_s = timeout_s
        self.baud = baud
        extra = f" ({detail})" if detail else ""
        super().__init__(
            f"no answer to identify from {port} within {timeout_s:.1f} s at {baud} baud{extra}: "
            "check the baud rate, the cable, and that the Pentabot firmware is flashed "
            "(`pentabot flash --port PORT`)"
        )


class VersionMismatchError(LinkError):
    """The firmware was built from another protocol spec than this host."""

    def __init__(
        self,
        board_version: tuple[int, int],
        board_hash: int,
        host_version: tuple[int, int],
        host_hash: int,
        reason: str,
    ):
        self.board_version = tuple(board_version)
        self.board_hash = board_hash
        self.host_version = tuple(host_version)
        self.host_hash = host_hash
        bv = f"{board_version[0]}.{board_version[1]}"
        hv = f"{host_version[0]}.{host_version[1]}"
        super().__init__(
            f"firmware speaks protocol {bv} (spec hash 0x{board_hash:08x}), host speaks {hv} "
            f"(spec hash 0x{host_hash:08x}): {reason}; reflash the board with `pentabot flash "
            "--port PORT` from this checkout, or use the host that matches the firmware"
        )


class BoardFaultError(LinkError):
    """The board reports a latched fault: coils are off until the fault is cleared."""

    def __init__(self, flags: int, names: Sequence[str], context: str = ""):
        self.flags = flags
        self.names = list(names)
        what = ", ".join(self.names) if self.names else "none"
        ctx = f"{context}: " if context else ""
        super().__init__(
            f"{ctx}board is in fault (flags 0x{flags:04x}: {what}); coils are off. Fix the cause, "
            "then clear it (`pentabot board clear --port PORT`, or BoardLink.clear_fault())"
        )


class CommandRefusedError(LinkError):
    """The board answered a command with a NAK."""

    def __init__(self, command: str, code: int, code_name: str, detail: str = ""):
        self.command = command
        self.code = code
        self.code_name = code_name
        super().__init__(f"board refused {command}: NAK {code_name} (code {code}){'; ' + detail if detail else ''}")


class LinkLostError(LinkError):
    """The link went down (unplugged, board reset, emulator exited) and did not come back."""

    def __init__(self, port: str, reason: str):
        self.port = port
        self.reason = reason
        super().__init__(
            f"lost the link to {port}: {reason}; coils are off (the board's watchdog trips when "
            "the host goes quiet). Check the cable and the board's power, then reconnect"
        )
