"""pentabot.protocol: the host <-> board protocol (spec.yaml), its generated messages and the codec.

Public API: the message dataclasses, PROTOCOL_VERSION, SPEC_HASH, encode(msg, seq) -> bytes
and FrameDecoder().feed(data) -> [(seq, message), ...] with counters of dropped frames.
"""

from pentabot.protocol.codec import (
    DecoderCounters,
    FrameDecoder,
    ProtocolError,
    cobs_decode,
    cobs_encode,
    crc16,
    decode_frame,
    encode,
)
from pentabot.protocol.generated import (
    CHANNELS,
    DEFAULT_TELEMETRY_PERIOD_MS,
    DEFAULT_WATCHDOG_TIMEOUT_MS,
    MAX_FRAME_BYTES,
    MAX_WATCHDOG_TIMEOUT_MS,
    MESSAGES,
    PROTOCOL_VERSION,
    PWM_FREQUENCY_HZ,
    PWM_TOP,
    SPEC_HASH,
    Ack,
    ClearFault,
    Configure,
    ConfigureAck,
    DutiesAck,
    EmergencyStop,
    FaultFlags,
    Identify,
    IdentifyReply,
    Message,
    Nak,
    NakCode,
    RequestTelemetry,
    ResetCause,
    SetDuties,
    Telemetry,
)

__all__ = [
    "Ack", "CHANNELS", "ClearFault", "Configure", "ConfigureAck", "DEFAULT_TELEMETRY_PERIOD_MS",
    "DEFAULT_WATCHDOG_TIMEOUT_MS", "DecoderCounters", "DutiesAck", "EmergencyStop", "FaultFlags", "FrameDecoder",
    "Identify", "IdentifyReply", "MAX_FRAME_BYTES", "MAX_WATCHDOG_TIMEOUT_MS", "MESSAGES", "Message", "Nak", "NakCode",
    "PROTOCOL_VERSION", "PWM_FREQUENCY_HZ", "PWM_TOP", "ProtocolError", "RequestTelemetry",
    "ResetCause", "SPEC_HASH", "SetDuties", "Telemetry", "cobs_decode", "cobs_encode", "crc16",
    "decode_frame", "encode",
]
