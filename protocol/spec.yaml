# The Maglev-Pentabot host <-> board protocol: the single source of truth.
# `python -m pentabot.protocol.codegen` turns this file into firmware/core/protocol_gen.h
# and protocol/generated.py; `--check` fails if either would change. The spec hash the
# board reports at identify is the CRC-32 of this file's canonical JSON form (parsed
# content, sorted keys), so comments and layout do not change it but any field or doc does.
#
# Bump `minor` for a compatible addition (new message), `major` for anything that changes
# an existing layout. A host refuses a board whose major version or spec hash differs.

version:
  major: 2
  minor: 0

framing:
  doc: >
    A frame is [msg_id u8][seq u8][payload][crc16 u16 little-endian], COBS-encoded and
    terminated by one 0x00 delimiter. The CRC covers msg_id, seq and payload. A receiver
    resynchronizes at the next 0x00 after garbage; empty frames (two 0x00 in a row) are
    ignored, so a sender may prefix a 0x00 to flush a half-received frame.
  encoding: COBS
  delimiter: 0
  max_frame_bytes: 64   # encoded frame including the delimiter
  max_raw_bytes: 62     # msg_id + seq + payload + crc before COBS (62 -> 63 encoded + 1)
  header_bytes: 2
  crc_bytes: 2
  crc:
    name: CRC-16/CCITT-FALSE
    poly: 0x1021
    init: 0xFFFF
    reflect: false
    xorout: 0x0000
    check: 0x29B1       # CRC of ASCII "123456789"
    byte_order: little

constants:
  channels: {value: 5, doc: "H-bridge channels on the board; a 2D rig uses 0 and 1 and keeps 2..4 at zero"}
  pwm_top: {value: 2000, doc: "Full drive in duty counts: the PWM timer counts 2000 ticks per period (ICR = 1999) and a duty of n counts is high for n ticks, so 2000 = always on"}
  pwm_frequency_hz: {value: 1000, doc: "PWM frequency of every channel"}
  default_watchdog_timeout_ms: {value: 100, doc: "communication watchdog timeout after reset"}
  default_telemetry_period_ms: {value: 20, doc: "longest gap between telemetry frames after reset; 0 = only on request"}
  min_watchdog_timeout_ms: {value: 10, doc: "smallest watchdog timeout configure accepts"}
  max_watchdog_timeout_ms: {value: 2000, doc: "largest watchdog timeout configure accepts (it cannot be disabled)"}
  max_telemetry_period_ms: {value: 1000, doc: "largest telemetry period configure accepts"}

enums:
  fault_flags:
    kind: bitfield
    type: u16
    doc: "Latched faults; any set bit means every coil is off until clear_fault."
    values:
      comm_timeout: {bit: 0, doc: "no valid set_duties within the watchdog timeout"}
      emergency_stop: {bit: 1, doc: "emergency_stop received"}
      loop_overrun: {bit: 2, doc: "one main-loop pass took longer than the watchdog timeout"}
      internal: {bit: 3, doc: "an internal consistency check failed"}
  reset_cause:
    kind: bitfield
    type: u8
    doc: >
      Why the board last reset, in the AVR MCUSR bit positions. The stock Mega bootloader
      (stk500v2) clears MCUSR before the firmware runs, so the firmware also keeps a marker in
      RAM that a reset does not clear (.noinit): watchdog when its watchdog interrupt recorded
      the time-out, external when the marker survived (RAM kept: reset pin or DTR), power_on
      when it did not. Where MCUSR reaches the firmware (no bootloader, Optiboot) its bits are
      reported as they are.
    values:
      power_on: {bit: 0, doc: "PORF: power-on reset"}
      external: {bit: 1, doc: "EXTRF: reset pin (e.g. DTR auto-reset when the port opens)"}
      brown_out: {bit: 2, doc: "BORF: supply brown-out"}
      watchdog: {bit: 3, doc: "WDRF: the hardware watchdog fired (main loop hung)"}
      jtag: {bit: 4, doc: "JTRF: JTAG reset"}
  nak_code:
    kind: enum
    type: u8
    doc: "Why the board refused a frame."
    values:
      bad_length: {value: 1, doc: "payload length does not match the message"}
      unknown_message: {value: 2, doc: "message id unknown to this firmware (or not host->board)"}
      bad_value: {value: 3, doc: "a field is outside its documented range; nothing was changed"}
      in_fault: {value: 4, doc: "set_duties refused: a fault is latched; send clear_fault first"}
      stale_seq: {value: 5, doc: "set_duties refused: its seq is not newer than the last applied one (a replay or a reordered frame); counted in stale_commands"}

# Message ids: host->board 0x01..0x7F, board->host 0x80..0xFF.
# Field types: u8 i8 u16 i16 u32 i32, all little-endian; `count` makes a fixed array.
messages:
  - name: identify
    id: 0x01
    direction: host_to_board
    doc: "Ask the board who it is; answered by identify_reply."
    fields: []

  - name: set_duties
    id: 0x02
    direction: host_to_board
    doc: >
      Drive every channel: signed duty in PWM counts, sign = current direction. Values beyond
      the configured duty limit (at most pwm_top) are clamped and counted. Feeds the
      communication watchdog. Answered by duties_ack (not by telemetry, which follows its own
      period), or by nak in_fault while a fault is latched, or nak stale_seq. Sequence check:
      while the watchdog is armed, a set_duties whose seq is not newer than the last applied
      one (serial-number order on u8: (seq - last) mod 256 in 1..127) is refused and counted;
      the check restarts (any seq accepted) after reset, identify, clear_fault, emergency_stop
      and a watchdog trip.
    fields:
      - {name: duties, type: i16, count: 5, unit: counts, range: [-2000, 2000], doc: "duty per channel; +-2000 = full drive"}

  - name: request_telemetry
    id: 0x03
    direction: host_to_board
    doc: "Ask for one telemetry frame now (does not feed the watchdog)."
    fields: []

  - name: configure
    id: 0x04
    direction: host_to_board
    doc: "Set the watchdog timeout, telemetry period and duty limit; answered by configure_ack, or nak bad_value (nothing changed)."
    fields:
      - {name: watchdog_timeout_ms, type: u16, unit: ms, range: [10, 2000], doc: "communication watchdog timeout"}
      - {name: telemetry_period_ms, type: u16, unit: ms, range: [0, 1000], doc: "longest gap between telemetry frames; 0 = only on request"}
      - {name: duty_limit, type: u16, unit: counts, range: [0, 2000], doc: "largest |duty| applied; larger commands are clamped"}

  - name: emergency_stop
    id: 0x05
    direction: host_to_board
    doc: "Every coil off at once and latch the emergency_stop fault; answered by ack."
    fields: []

  - name: clear_fault
    id: 0x06
    direction: host_to_board
    doc: "Clear latched faults; coils stay off until the next set_duties, which re-arms the watchdog. Answered by ack."
    fields: []

  - name: identify_reply
    id: 0x81
    direction: board_to_host
    doc: "The board's identity, its protocol and spec, and its settings in effect."
    fields:
      - {name: protocol_major, type: u8, doc: "version.major of the spec the firmware was built from"}
      - {name: protocol_minor, type: u8, doc: "version.minor of the spec the firmware was built from"}
      - {name: spec_hash, type: u32, doc: "CRC-32 of the canonical spec the firmware was built from"}
      - {name: firmware_major, type: u8, doc: "firmware version"}
      - {name: firmware_minor, type: u8, doc: "firmware version"}
      - {name: firmware_patch, type: u8, doc: "firmware version"}
      - {name: build_id, type: u32, doc: "build identifier (e.g. commit or build time), set by the build"}
      - {name: channels, type: u8, doc: "number of H-bridge channels"}
      - {name: pwm_frequency_hz, type: u16, unit: Hz, doc: "PWM frequency"}
      - {name: pwm_top, type: u16, unit: counts, doc: "largest duty in counts"}
      - {name: watchdog_timeout_ms, type: u16, unit: ms, doc: "communication watchdog timeout in effect"}
      - {name: telemetry_period_ms, type: u16, unit: ms, doc: "telemetry period in effect"}
      - {name: duty_limit, type: u16, unit: counts, doc: "duty limit in effect"}
      - {name: reset_cause, type: u8, enum: reset_cause, doc: "reset_cause bits of the last reset"}

  - name: telemetry
    id: 0x82
    direction: board_to_host
    doc: >
      Board state: sent on request_telemetry and whenever telemetry_period_ms passed since the
      last telemetry frame (not after each set_duties: duties_ack answers those). Counters wrap.
    fields:
      - {name: applied, type: i16, count: 5, unit: counts, range: [-2000, 2000], doc: "duty applied per channel now, sign = direction"}
      - {name: faults, type: u16, enum: fault_flags, doc: "latched fault_flags bits"}
      - {name: good_frames, type: u32, doc: "frames received with a valid CRC"}
      - {name: crc_errors, type: u32, doc: "frames dropped for a CRC mismatch"}
      - {name: framing_errors, type: u32, doc: "frames dropped for bad COBS, too short or over-long"}
      - {name: unknown_messages, type: u32, doc: "frames with an unknown message id or a bad payload length"}
      - {name: overruns, type: u32, doc: "receive overrun events: a run of bytes lost to a full receive buffer or a UART data overrun counts once"}
      - {name: clamped, type: u32, doc: "duties clamped to the duty limit"}
      - {name: tx_dropped, type: u32, doc: "outgoing frames dropped for lack of transmit room"}
      - {name: last_seq, type: u8, doc: "seq of the last good frame received"}
      - {name: uptime_ms, type: u32, unit: ms, doc: "time since reset"}
      - {name: worst_loop_us, type: u32, unit: us, doc: "longest main-loop pass since reset"}
      - {name: stale_commands, type: u32, doc: "set_duties refused with nak stale_seq"}

  - name: duties_ack
    id: 0x83
    direction: board_to_host
    doc: >
      The answer to every accepted set_duties (18 bytes on the wire, against 59 for telemetry):
      which frame it answers and the duties the board applied for it, after clamping. It is
      only sent for an accepted command, so no fault was latched when it was applied (a
      refused one gets a nak instead). A host that needs the applied duties every cycle reads
      them here; the counters and faults come with telemetry at its own period.
    fields:
      - {name: acked_seq, type: u8, doc: "seq of the set_duties this answers"}
      - {name: clamped_mask, type: u8, doc: "bit ch set: channel ch was clamped to the duty limit in this command"}
      - {name: applied, type: i16, count: 5, unit: counts, range: [-2000, 2000], doc: "duty applied per channel, sign = direction"}

  - name: configure_ack
    id: 0x84
    direction: board_to_host
    doc: "The settings in effect after configure."
    fields:
      - {name: watchdog_timeout_ms, type: u16, unit: ms, doc: "communication watchdog timeout"}
      - {name: telemetry_period_ms, type: u16, unit: ms, doc: "telemetry period"}
      - {name: duty_limit, type: u16, unit: counts, doc: "duty limit"}

  - name: ack
    id: 0x85
    direction: board_to_host
    doc: "A frame was accepted (emergency_stop, clear_fault)."
    fields:
      - {name: acked_id, type: u8, doc: "msg_id of the accepted frame"}
      - {name: acked_seq, type: u8, doc: "seq of the accepted frame"}
      - {name: faults, type: u16, enum: fault_flags, doc: "fault_flags bits after handling it"}

  - name: nak
    id: 0x8F
    direction: board_to_host
    doc: "A frame with a valid CRC was refused."
    fields:
      - {name: code, type: u8, enum: nak_code, doc: "nak_code: why"}
      - {name: refers_id, type: u8, doc: "msg_id of the refused frame"}
      - {name: refers_seq, type: u8, doc: "seq of the refused frame"}
