"""Generated from protocol/spec.yaml by protocol/codegen.py: do not edit; regenerate.

Protocol constants, enums and one dataclass per message with its little-endian struct layout.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass
from typing import ClassVar

PROTOCOL_VERSION = (2, 0)
SPEC_HASH = 0x9B523501
MAX_FRAME_BYTES = 64  # encoded, incl. delimiter
MAX_RAW_BYTES = 62  # id + seq + payload + crc
HEADER_BYTES = 2
CRC_BYTES = 2
CRC_POLY = 0x1021  # CRC-16/CCITT-FALSE
CRC_INIT = 0xFFFF
CRC_CHECK = 0x29B1  # CRC of the ASCII bytes 123456789
CHANNELS = 5  # H-bridge channels on the board; a 2D rig uses 0 and 1 and keeps 2..4 at zero
PWM_TOP = 2000  # Full drive in duty counts: the PWM timer counts 2000 ticks per period (ICR = 1999) and a duty of n counts is high for n ticks, so 2000 = always on
PWM_FREQUENCY_HZ = 1000  # PWM frequency of every channel
DEFAULT_WATCHDOG_TIMEOUT_MS = 100  # communication watchdog timeout after reset
DEFAULT_TELEMETRY_PERIOD_MS = 20  # longest gap between telemetry frames after reset; 0 = only on request
MIN_WATCHDOG_TIMEOUT_MS = 10  # smallest watchdog timeout configure accepts
MAX_WATCHDOG_TIMEOUT_MS = 2000  # largest watchdog timeout configure accepts (it cannot be disabled)
MAX_TELEMETRY_PERIOD_MS = 1000  # largest telemetry period configure accepts


class FaultFlags(enum.IntFlag):
    """Latched faults; any set bit means every coil is off until clear_fault."""

    COMM_TIMEOUT = 0x1  # no valid set_duties within the watchdog timeout
    EMERGENCY_STOP = 0x2  # emergency_stop received
    LOOP_OVERRUN = 0x4  # one main-loop pass took longer than the watchdog timeout
    INTERNAL = 0x8  # an internal consistency check failed


class ResetCause(enum.IntFlag):
    """Why the board last reset, in the AVR MCUSR bit positions. The stock Mega bootloader (stk500v2) clears MCUSR before the firmware runs, so the firmware also keeps a marker in RAM that a reset does not clear (.noinit): watchdog when its watchdog interrupt recorded the time-out, external when the marker survived (RAM kept: reset pin or DTR), power_on when it did not. Where MCUSR reaches the firmware (no bootloader, Optiboot) its bits are reported as they are.
"""

    POWER_ON = 0x1  # PORF: power-on reset
    EXTERNAL = 0x2  # EXTRF: reset pin (e.g. DTR auto-reset when the port opens)
    BROWN_OUT = 0x4  # BORF: supply brown-out
    WATCHDOG = 0x8  # WDRF: the hardware watchdog fired (main loop hung)
    JTAG = 0x10  # JTRF: JTAG reset


class NakCode(enum.IntEnum):
    """Why the board refused a frame."""

    BAD_LENGTH = 0x1  # payload length does not match the message
    UNKNOWN_MESSAGE = 0x2  # message id unknown to this firmware (or not host->board)
    BAD_VALUE = 0x3  # a field is outside its documented range; nothing was changed
    IN_FAULT = 0x4  # set_duties refused: a fault is latched; send clear_fault first
    STALE_SEQ = 0x5  # set_duties refused: its seq is not newer than the last applied one (a replay or a reordered frame); counted in stale_commands


@dataclass(frozen=True)
class FieldInfo:
    """One field of a message: wire type, array count, unit, documented range."""

    name: str
    type: str
    count: int
    unit: str
    range: tuple[int, int] | None
    doc: str


class Message:
    """Base of every message dataclass."""

    MSG_ID: ClassVar[int]
    NAME: ClassVar[str]
    DIRECTION: ClassVar[str]
    FORMAT: ClassVar[struct.Struct]
    FIELDS: ClassVar[tuple[FieldInfo, ...]]


@dataclass(frozen=True)
class Identify(Message):
    """identify (host_to_board): Ask the board who it is; answered by identify_reply."""

    MSG_ID: ClassVar[int] = 0x01
    NAME: ClassVar[str] = 'identify'
    DIRECTION: ClassVar[str] = 'host_to_board'
    FORMAT: ClassVar[struct.Struct] = struct.Struct('<')
    FIELDS: ClassVar[tuple[FieldInfo, ...]] = (
    )


@dataclass(frozen=True)
class SetDuties(Message):
    """set_duties (host_to_board): Drive every channel: signed duty in PWM counts, sign = current direction. Values beyond the configured duty limit (at most pwm_top) are clamped and counted. Feeds the communication watchdog. Answered by duties_ack (not by telemetry, which follows its own period), or by nak in_fault while a fault is latched, or nak stale_seq. Sequence check: while the watchdog is armed, a set_duties whose seq is not newer than the last applied one (serial-number order on u8: (seq - last) mod 256 in 1..127) is refused and counted; the check restarts (any seq accepted) after reset, identify, clear_fault, emergency_stop and a watchdog trip."""

    MSG_ID: ClassVar[int] = 0x02
    NAME: ClassVar[str] = 'set_duties'
    DIRECTION: ClassVar[str] = 'host_to_board'
    FORMAT: ClassVar[struct.Struct] = struct.Struct('<5h')
    FIELDS: ClassVar[tuple[FieldInfo, ...]] = (
        FieldInfo('duties', 'i16', 5, 'counts', (-2000, 2000), 'duty per channel; +-2000 = full drive'),
    )

    duties: tuple[int, ...] = (0, 0, 0, 0, 0)  # duty per channel; +-2000 = full drive [counts]


@dataclass(frozen=True)
class RequestTelemetry(Message):
    """request_telemetry (host_to_board): Ask for one telemetry frame now (does not feed the watchdog)."""

    MSG_ID: ClassVar[int] = 0x03
    NAME: ClassVar[str] = 'request_telemetry'
    DIRECTION: ClassVar[str] = 'host_to_board'
    FORMAT: ClassVar[struct.Struct] = struct.Struct('<')
    FIELDS: ClassVar[tuple[FieldInfo, ...]] = (
    )


@dataclass(frozen=True)
class Configure(Message):
    """configure (host_to_board): Set the watchdog timeout, telemetry period and duty limit; answered by configure_ack, or nak bad_value (nothing changed)."""

    MSG_ID: ClassVar[int] = 0x04
    NAME: ClassVar[str] = 'configure'
    DIRECTION: ClassVar[str] = 'host_to_board'
    FORMAT: ClassVar[struct.Struct] = struct.Struct('<HHH')
    FIELDS: ClassVar[tuple[FieldInfo, ...]] = (
        FieldInfo('watchdog_timeout_ms', 'u16', 1, 'ms', (10, 2000), 'communication watchdog timeout'),
        FieldInfo('telemetry_period_ms', 'u16', 1, 'ms', (0, 1000), 'longest gap between telemetry frames; 0 = only on request'),
        FieldInfo('duty_limit', 'u16', 1, 'counts', (0, 2000), 'largest |duty| applied; larger commands are clamped'),
    )

    watchdog_timeout_ms: int = 0  # communication watchdog timeout [ms]
    telemetry_period_ms: int = 0  # longest gap between telemetry frames; 0 = only on request [ms]
    duty_limit: int = 0  # largest |duty| applied; larger commands are clamped [counts]


@dataclass(frozen=True)
class EmergencyStop(Message):
    """emergency_stop (host_to_board): Every coil off at once and latch the emergency_stop fault; answered by ack."""

    MSG_ID: ClassVar[int] = 0x05
    NAME: ClassVar[str] = 'emergency_stop'
    DIRECTION: ClassVar[str] = 'host_to_board'
    FORMAT: ClassVar[struct.Struct] = struct.Struct('<')
    FIELDS: ClassVar[tuple[FieldInfo, ...]] = (
    )


@dataclass(frozen=True)
class ClearFault(Message):
    """clear_fault (host_to_board): Clear latched faults; coils stay off until the next set_duties, which re-arms the watchdog. Answered by ack."""

    MSG_ID: ClassVar[int] = 0x06
    NAME: ClassVar[str] = 'clear_fault'
    DIRECTION: ClassVar[str] = 'host_to_board'
    FORMAT: ClassVar[struct.Struct] = struct.Struct('<')
    FIELDS: ClassVar[tuple[FieldInfo, ...]] = (
    )


@dataclass(frozen=True)
class IdentifyReply(Message):
    """identify_reply (board_to_host): The board's identity, its protocol and spec, and its settings in effect."""

    MSG_ID: ClassVar[int] = 0x81
    NAME: ClassVar[str] = 'identify_reply'
    DIRECTION: ClassVar[str] = 'board_to_host'
    FORMAT: ClassVar[struct.Struct] = struct.Struct('<BBIBBBIBHHHHHB')
    FIELDS: ClassVar[tuple[FieldInfo, ...]] = (
        FieldInfo('protocol_major', 'u8', 1, '', None, 'version.major of the spec the firmware was built from'),
        FieldInfo('protocol_minor', 'u8', 1, '', None, 'version.minor of the spec the firmware was built from'),
        FieldInfo('spec_hash', 'u32', 1, '', None, 'CRC-32 of the canonical spec the firmware was built from'),
        FieldInfo('firmware_major', 'u8', 1, '', None, 'firmware version'),
        FieldInfo('firmware_minor', 'u8', 1, '', None, 'firmware version'),
        FieldInfo('firmware_patch', 'u8', 1, '', None, 'firmware version'),
        FieldInfo('build_id', 'u32', 1, '', None, 'build identifier (e.g. commit or build time), set by the build'),
        FieldInfo('channels', 'u8', 1, '', None, 'number of H-bridge channels'),
        FieldInfo('pwm_frequency_hz', 'u16', 1, 'Hz', None, 'PWM frequency'),
        FieldInfo('pwm_top', 'u16', 1, 'counts', None, 'largest duty in counts'),
        FieldInfo('watchdog_timeout_ms', 'u16', 1, 'ms', None, 'communication watchdog timeout in effect'),
        FieldInfo('telemetry_period_ms', 'u16', 1, 'ms', None, 'telemetry period in effect'),
        FieldInfo('duty_limit', 'u16', 1, 'counts', None, 'duty limit in effect'),
        FieldInfo('reset_cause', 'u8', 1, '', None, 'reset_cause bits of the last reset'),
    )

    protocol_major: int = 0  # version.major of the spec the firmware was built from
    protocol_minor: int = 0  # version.minor of the spec the firmware was built from
    spec_hash: int = 0  # CRC-32 of the canonical spec the firmware was built from
    firmware_major: int = 0  # firmware version
    firmware_minor: int = 0  # firmware version
    firmware_patch: int = 0  # firmware version
    build_id: int = 0  # build identifier (e.g. commit or build time), set by the build
    channels: int = 0  # number of H-bridge channels
    pwm_frequency_hz: int = 0  # PWM frequency [Hz]
    pwm_top: int = 0  # largest duty in counts [counts]
    watchdog_timeout_ms: int = 0  # communication watchdog timeout in effect [ms]
    telemetry_period_ms: int = 0  # telemetry period in effect [ms]
    duty_limit: int = 0  # duty limit in effect [counts]
    reset_cause: int = 0  # reset_cause bits of the last reset


@dataclass(frozen=True)
class Telemetry(Message):
    """telemetry (board_to_host): Board state: sent on request_telemetry and whenever telemetry_period_ms passed since the last telemetry frame (not after each set_duties: duties_ack answers those). Counters wrap."""

    MSG_ID: ClassVar[int] = 0x82
    NAME: ClassVar[str] = 'telemetry'
    DIRECTION: ClassVar[str] = 'board_to_host'
    FORMAT: ClassVar[struct.Struct] = struct.Struct('<5hHIIIIIIIBIII')
    FIELDS: ClassVar[tuple[FieldInfo, ...]] = (
        FieldInfo('applied', 'i16', 5, 'counts', (-2000, 2000), 'duty applied per channel now, sign = direction'),
        FieldInfo('faults', 'u16', 1, '', None, 'latched fault_flags bits'),
        FieldInfo('good_frames', 'u32', 1, '', None, 'frames received with a valid CRC'),
        FieldInfo('crc_errors', 'u32', 1, '', None, 'frames dropped for a CRC mismatch'),
        FieldInfo('framing_errors', 'u32', 1, '', None, 'frames dropped for bad COBS, too short or over-long'),
        FieldInfo('unknown_messages', 'u32', 1, '', None, 'frames with an unknown message id or a bad payload length'),
        FieldInfo('overruns', 'u32', 1, '', None, 'receive overrun events: a run of bytes lost to a full receive buffer or a UART data overrun counts once'),
        FieldInfo('clamped', 'u32', 1, '', None, 'duties clamped to the duty limit'),
        FieldInfo('tx_dropped', 'u32', 1, '', None, 'outgoing frames dropped for lack of transmit room'),
        FieldInfo('last_seq', 'u8', 1, '', None, 'seq of the last good frame received'),
        FieldInfo('uptime_ms', 'u32', 1, 'ms', None, 'time since reset'),
        FieldInfo('worst_loop_us', 'u32', 1, 'us', None, 'longest main-loop pass since reset'),
        FieldInfo('stale_commands', 'u32', 1, '', None, 'set_duties refused with nak stale_seq'),
    )

    applied: tuple[int, ...] = (0, 0, 0, 0, 0)  # duty applied per channel now, sign = direction [counts]
    faults: int = 0  # latched fault_flags bits
    good_frames: int = 0  # frames received with a valid CRC
    crc_errors: int = 0  # frames dropped for a CRC mismatch
    framing_errors: int = 0  # frames dropped for bad COBS, too short or over-long
    unknown_messages: int = 0  # frames with an unknown message id or a bad payload length
    overruns: int = 0  # receive overrun events: a run of bytes lost to a full receive buffer or a UART data overrun counts once
    clamped: int = 0  # duties clamped to the duty limit
    tx_dropped: int = 0  # outgoing frames dropped for lack of transmit room
    last_seq: int = 0  # seq of the last good frame received
    uptime_ms: int = 0  # time since reset [ms]
    worst_loop_us: int = 0  # longest main-loop pass since reset [us]
    stale_commands: int = 0  # set_duties refused with nak stale_seq


@dataclass(frozen=True)
class DutiesAck(Message):
    """duties_ack (board_to_host): The answer to every accepted set_duties (18 bytes on the wire, against 59 for telemetry): which frame it answers and the duties the board applied for it, after clamping. It is only sent for an accepted command, so no fault was latched when it was applied (a refused one gets a nak instead). A host that needs the applied duties every cycle reads them here; the counters and faults come with telemetry at its own period."""

    MSG_ID: ClassVar[int] = 0x83
    NAME: ClassVar[str] = 'duties_ack'
    DIRECTION: ClassVar[str] = 'board_to_host'
    FORMAT: ClassVar[struct.Struct] = struct.Struct('<BB5h')
    FIELDS: ClassVar[tuple[FieldInfo, ...]] = (
        FieldInfo('acked_seq', 'u8', 1, '', None, 'seq of the set_duties this answers'),
        FieldInfo('clamped_mask', 'u8', 1, '', None, 'bit ch set: channel ch was clamped to the duty limit in this command'),
        FieldInfo('applied', 'i16', 5, 'counts', (-2000, 2000), 'duty applied per channel, sign = direction'),
    )

    acked_seq: int = 0  # seq of the set_duties this answers
    clamped_mask: int = 0  # bit ch set: channel ch was clamped to the duty limit in this command
    applied: tuple[int, ...] = (0, 0, 0, 0, 0)  # duty applied per channel, sign = direction [counts]


@dataclass(frozen=True)
class ConfigureAck(Message):
    """configure_ack (board_to_host): The settings in effect after configure."""

    MSG_ID: ClassVar[int] = 0x84
    NAME: ClassVar[str] = 'configure_ack'
    DIRECTION: ClassVar[str] = 'board_to_host'
    FORMAT: ClassVar[struct.Struct] = struct.Struct('<HHH')
    FIELDS: ClassVar[tuple[FieldInfo, ...]] = (
        FieldInfo('watchdog_timeout_ms', 'u16', 1, 'ms', None, 'communication watchdog timeout'),
        FieldInfo('telemetry_period_ms', 'u16', 1, 'ms', None, 'telemetry period'),
        FieldInfo('duty_limit', 'u16', 1, 'counts', None, 'duty limit'),
    )

    watchdog_timeout_ms: int = 0  # communication watchdog timeout [ms]
    telemetry_period_ms: int = 0  # telemetry period [ms]
    duty_limit: int = 0  # duty limit [counts]


@dataclass(frozen=True)
class Ack(Message):
    """ack (board_to_host): A frame was accepted (emergency_stop, clear_fault)."""

    MSG_ID: ClassVar[int] = 0x85
    NAME: ClassVar[str] = 'ack'
    DIRECTION: ClassVar[str] = 'board_to_host'
    FORMAT: ClassVar[struct.Struct] = struct.Struct('<BBH')
    FIELDS: ClassVar[tuple[FieldInfo, ...]] = (
        FieldInfo('acked_id', 'u8', 1, '', None, 'msg_id of the accepted frame'),
        FieldInfo('acked_seq', 'u8', 1, '', None, 'seq of the accepted frame'),
        FieldInfo('faults', 'u16', 1, '', None, 'fault_flags bits after handling it'),
    )

    acked_id: int = 0  # msg_id of the accepted frame
    acked_seq: int = 0  # seq of the accepted frame
    faults: int = 0  # fault_flags bits after handling it


@dataclass(frozen=True)
class Nak(Message):
    """nak (board_to_host): A frame with a valid CRC was refused."""

    MSG_ID: ClassVar[int] = 0x8F
    NAME: ClassVar[str] = 'nak'
    DIRECTION: ClassVar[str] = 'board_to_host'
    FORMAT: ClassVar[struct.Struct] = struct.Struct('<BBB')
    FIELDS: ClassVar[tuple[FieldInfo, ...]] = (
        FieldInfo('code', 'u8', 1, '', None, 'nak_code: why'),
        FieldInfo('refers_id', 'u8', 1, '', None, 'msg_id of the refused frame'),
        FieldInfo('refers_seq', 'u8', 1, '', None, 'seq of the refused frame'),
    )

    code: int = 0  # nak_code: why
    refers_id: int = 0  # msg_id of the refused frame
    refers_seq: int = 0  # seq of the refused frame


MESSAGES: dict[int, type[Message]] = {
    0x01: Identify,
    0x02: SetDuties,
    0x03: RequestTelemetry,
    0x04: Configure,
    0x05: EmergencyStop,
    0x06: ClearFault,
    0x81: IdentifyReply,
    0x82: Telemetry,
    0x83: DutiesAck,
    0x84: ConfigureAck,
    0x85: Ack,
    0x8F: Nak,
}
