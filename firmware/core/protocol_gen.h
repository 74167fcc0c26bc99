// Generated from protocol/spec.yaml by protocol/codegen.py: do not edit; regenerate.
// Protocol constants, enums and packed little-endian codecs of every message (no heap).
#pragma once
#include <stdint.h>

namespace pentabot {
namespace proto {

constexpr uint8_t kVersionMajor = 2;
constexpr uint8_t kVersionMinor = 0;
constexpr uint32_t kSpecHash = 0x9B523501UL;
constexpr uint8_t kMaxFrameBytes = 64;  // encoded, incl. delimiter
constexpr uint8_t kMaxRawBytes = 62;  // id + seq + payload + crc
constexpr uint8_t kHeaderBytes = 2;
constexpr uint8_t kCrcBytes = 2;
constexpr uint16_t kCrcPoly = 0x1021;  // CRC-16/CCITT-FALSE
constexpr uint16_t kCrcInit = 0xFFFF;
constexpr uint16_t kCrcCheck = 0x29B1;  // CRC of the ASCII bytes 123456789
constexpr uint8_t kChannels = 5;  // H-bridge channels on the board; a 2D rig uses 0 and 1 and keeps 2..4 at zero
constexpr uint16_t kPwmTop = 2000;  // Full drive in duty counts: the PWM timer counts 2000 ticks per period (ICR = 1999) and a duty of n counts is high for n ticks, so 2000 = always on
constexpr uint16_t kPwmFrequencyHz = 1000;  // PWM frequency of every channel
constexpr uint8_t kDefaultWatchdogTimeoutMs = 100;  // communication watchdog timeout after reset
constexpr uint8_t kDefaultTelemetryPeriodMs = 20;  // longest gap between telemetry frames after reset; 0 = only on request
constexpr uint8_t kMinWatchdogTimeoutMs = 10;  // smallest watchdog timeout configure accepts
constexpr uint16_t kMaxWatchdogTimeoutMs = 2000;  // largest watchdog timeout configure accepts (it cannot be disabled)
constexpr uint16_t kMaxTelemetryPeriodMs = 1000;  // largest telemetry period configure accepts

// Latched faults; any set bit means every coil is off until clear_fault.
namespace fault_flags {
constexpr uint16_t kCommTimeout = 0x1;  // no valid set_duties within the watchdog timeout
constexpr uint16_t kEmergencyStop = 0x2;  // emergency_stop received
constexpr uint16_t kLoopOverrun = 0x4;  // one main-loop pass took longer than the watchdog timeout
constexpr uint16_t kInternal = 0x8;  // an internal consistency check failed
}

// Why the board last reset, in the AVR MCUSR bit positions. The stock Mega bootloader (stk500v2) clears MCUSR before the firmware runs, so the firmware also keeps a marker in RAM that a reset does not clear (.noinit): watchdog when its watchdog interrupt recorded the time-out, external when the marker survived (RAM kept: reset pin or DTR), power_on when it did not. Where MCUSR reaches the firmware (no bootloader, Optiboot) its bits are reported as they are.

namespace reset_cause {
constexpr uint8_t kPowerOn = 0x1;  // PORF: power-on reset
constexpr uint8_t kExternal = 0x2;  // EXTRF: reset pin (e.g. DTR auto-reset when the port opens)
constexpr uint8_t kBrownOut = 0x4;  // BORF: supply brown-out
constexpr uint8_t kWatchdog = 0x8;  // WDRF: the hardware watchdog fired (main loop hung)
constexpr uint8_t kJtag = 0x10;  // JTRF: JTAG reset
}

// Why the board refused a frame.
namespace nak_code {
constexpr uint8_t kBadLength = 0x1;  // payload length does not match the message
constexpr uint8_t kUnknownMessage = 0x2;  // message id unknown to this firmware (or not host->board)
constexpr uint8_t kBadValue = 0x3;  // a field is outside its documented range; nothing was changed
constexpr uint8_t kInFault = 0x4;  // set_duties refused: a fault is latched; send clear_fault first
constexpr uint8_t kStaleSeq = 0x5;  // set_duties refused: its seq is not newer than the last applied one (a replay or a reordered frame); counted in stale_commands
}

// identify (host_to_board): Ask the board who it is; answered by identify_reply.
struct Identify {
  static constexpr uint8_t kId = 0x01;
  static constexpr uint8_t kSize = 0;
};

// set_duties (host_to_board): Drive every channel: signed duty in PWM counts, sign = current direction. Values beyond the configured duty limit (at most pwm_top) are clamped and counted. Feeds the communication watchdog. Answered by duties_ack (not by telemetry, which follows its own period), or by nak in_fault while a fault is latched, or nak stale_seq. Sequence check: while the watchdog is armed, a set_duties whose seq is not newer than the last applied one (serial-number order on u8: (seq - last) mod 256 in 1..127) is refused and counted; the check restarts (any seq accepted) after reset, identify, clear_fault, emergency_stop and a watchdog trip.
struct SetDuties {
  static constexpr uint8_t kId = 0x02;
  static constexpr uint8_t kSize = 10;
  int16_t duties[5];  // duty per channel; +-2000 = full drive [counts]
};

// request_telemetry (host_to_board): Ask for one telemetry frame now (does not feed the watchdog).
struct RequestTelemetry {
  static constexpr uint8_t kId = 0x03;
  static constexpr uint8_t kSize = 0;
};

// configure (host_to_board): Set the watchdog timeout, telemetry period and duty limit; answered by configure_ack, or nak bad_value (nothing changed).
struct Configure {
  static constexpr uint8_t kId = 0x04;
  static constexpr uint8_t kSize = 6;
  uint16_t watchdog_timeout_ms;  // communication watchdog timeout [ms]
  uint16_t telemetry_period_ms;  // longest gap between telemetry frames; 0 = only on request [ms]
  uint16_t duty_limit;  // largest |duty| applied; larger commands are clamped [counts]
};

// emergency_stop (host_to_board): Every coil off at once and latch the emergency_stop fault; answered by ack.
struct EmergencyStop {
  static constexpr uint8_t kId = 0x05;
  static constexpr uint8_t kSize = 0;
};

// clear_fault (host_to_board): Clear latched faults; coils stay off until the next set_duties, which re-arms the watchdog. Answered by ack.
struct ClearFault {
  static constexpr uint8_t kId = 0x06;
  static constexpr uint8_t kSize = 0;
};

// identify_reply (board_to_host): The board's identity, its protocol and spec, and its settings in effect.
struct IdentifyReply {
  static constexpr uint8_t kId = 0x81;
  static constexpr uint8_t kSize = 25;
  uint8_t protocol_major;  // version.major of the spec the firmware was built from
  uint8_t protocol_minor;  // version.minor of the spec the firmware was built from
  uint32_t spec_hash;  // CRC-32 of the canonical spec the firmware was built from
  uint8_t firmware_major;  // firmware version
  uint8_t firmware_minor;  // firmware version
  uint8_t firmware_patch;  // firmware version
  uint32_t build_id;  // build identifier (e.g. commit or build time), set by the build
  uint8_t channels;  // number of H-bridge channels
  uint16_t pwm_frequency_hz;  // PWM frequency [Hz]
  uint16_t pwm_top;  // largest duty in counts [counts]
  uint16_t watchdog_timeout_ms;  // communication watchdog timeout in effect [ms]
  uint16_t telemetry_period_ms;  // telemetry period in effect [ms]
  uint16_t duty_limit;  // duty limit in effect [counts]
  uint8_t reset_cause;  // reset_cause bits of the last reset
};

// telemetry (board_to_host): Board state: sent on request_telemetry and whenever telemetry_period_ms passed since the last telemetry frame (not after each set_duties: duties_ack answers those). Counters wrap.
struct Telemetry {
  static constexpr uint8_t kId = 0x82;
  static constexpr uint8_t kSize = 53;
  int16_t applied[5];  // duty applied per channel now, sign = direction [counts]
  uint16_t faults;  // latched fault_flags bits
  uint32_t good_frames;  // frames received with a valid CRC
  uint32_t crc_errors;  // frames dropped for a CRC mismatch
  uint32_t framing_errors;  // frames dropped for bad COBS, too short or over-long
  uint32_t unknown_messages;  // frames with an unknown message id or a bad payload length
  uint32_t overruns;  // receive overrun events: a run of bytes lost to a full receive buffer or a UART data overrun counts once
  uint32_t clamped;  // duties clamped to the duty limit
  uint32_t tx_dropped;  // outgoing frames dropped for lack of transmit room
  uint8_t last_seq;  // seq of the last good frame received
  uint32_t uptime_ms;  // time since reset [ms]
  uint32_t worst_loop_us;  // longest main-loop pass since reset [us]
  uint32_t stale_commands;  // set_duties refused with nak stale_seq
};

// duties_ack (board_to_host): The answer to every accepted set_duties (18 bytes on the wire, against 59 for telemetry): which frame it answers and the duties the board applied for it, after clamping. It is only sent for an accepted command, so no fault was latched when it was applied (a refused one gets a nak instead). A host that needs the applied duties every cycle reads them here; the counters and faults come with telemetry at its own period.
struct DutiesAck {
  static constexpr uint8_t kId = 0x83;
  static constexpr uint8_t kSize = 12;
  uint8_t acked_seq;  // seq of the set_duties this answers
  uint8_t clamped_mask;  // bit ch set: channel ch was clamped to the duty limit in this command
  int16_t applied[5];  // duty applied per channel, sign = direction [counts]
};

// configure_ack (board_to_host): The settings in effect after configure.
struct ConfigureAck {
  static constexpr uint8_t kId = 0x84;
  static constexpr uint8_t kSize = 6;
  uint16_t watchdog_timeout_ms;  // communication watchdog timeout [ms]
  uint16_t telemetry_period_ms;  // telemetry period [ms]
  uint16_t duty_limit;  // duty limit [counts]
};

// ack (board_to_host): A frame was accepted (emergency_stop, clear_fault).
struct Ack {
  static constexpr uint8_t kId = 0x85;
  static constexpr uint8_t kSize = 4;
  uint8_t acked_id;  // msg_id of the accepted frame
  uint8_t acked_seq;  // seq of the accepted frame
  uint16_t faults;  // fault_flags bits after handling it
};

// nak (board_to_host): A frame with a valid CRC was refused.
struct Nak {
  static constexpr uint8_t kId = 0x8F;
  static constexpr uint8_t kSize = 3;
  uint8_t code;  // nak_code: why
  uint8_t refers_id;  // msg_id of the refused frame
  uint8_t refers_seq;  // seq of the refused frame
};

namespace detail {
#define PENTABOT_PROTO_INLINE __attribute__((always_inline)) inline
PENTABOT_PROTO_INLINE void put_u8(uint8_t*& p, uint8_t v) { *p++ = v; }
PENTABOT_PROTO_INLINE void put_u16(uint8_t*& p, uint16_t v) { *p++ = (uint8_t)v; *p++ = (uint8_t)(v >> 8); }
PENTABOT_PROTO_INLINE void put_u32(uint8_t*& p, uint32_t v) {
  *p++ = (uint8_t)v; *p++ = (uint8_t)(v >> 8); *p++ = (uint8_t)(v >> 16); *p++ = (uint8_t)(v >> 24);
}
inline uint8_t get_u8(const uint8_t*& p) { return *p++; }
inline uint16_t get_u16(const uint8_t*& p) { uint16_t v = (uint16_t)(p[0] | ((uint16_t)p[1] << 8)); p += 2; return v; }
inline uint32_t get_u32(const uint8_t*& p) {
  uint32_t v = (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
  p += 4;
  return v;
}
}  // namespace detail

// Writes Identify::kSize bytes; returns the count.
inline uint8_t encode_payload(const Identify& m, uint8_t* out) {
  (void)m;
  (void)out;
  return Identify::kSize;
}
// False (m untouched) unless len == Identify::kSize.
inline bool decode_payload(const uint8_t* in, uint8_t len, Identify& m) {
  if (len != Identify::kSize) return false;
  (void)in;
  (void)m;
  return true;
}

// Writes SetDuties::kSize bytes; returns the count.
inline uint8_t encode_payload(const SetDuties& m, uint8_t* out) {
  uint8_t* p = out;
  for (uint8_t i = 0; i < 5; ++i) detail::put_u16(p, (uint16_t)m.duties[i]);
  return SetDuties::kSize;
}
// False (m untouched) unless len == SetDuties::kSize.
inline bool decode_payload(const uint8_t* in, uint8_t len, SetDuties& m) {
  if (len != SetDuties::kSize) return false;
  const uint8_t* p = in;
  for (uint8_t i = 0; i < 5; ++i) m.duties[i] = (int16_t)detail::get_u16(p);
  return true;
}

// Writes RequestTelemetry::kSize bytes; returns the count.
inline uint8_t encode_payload(const RequestTelemetry& m, uint8_t* out) {
  (void)m;
  (void)out;
  return RequestTelemetry::kSize;
}
// False (m untouched) unless len == RequestTelemetry::kSize.
inline bool decode_payload(const uint8_t* in, uint8_t len, RequestTelemetry& m) {
  if (len != RequestTelemetry::kSize) return false;
  (void)in;
  (void)m;
  return true;
}

// Writes Configure::kSize bytes; returns the count.
inline uint8_t encode_payload(const Configure& m, uint8_t* out) {
  uint8_t* p = out;
  detail::put_u16(p, (uint16_t)m.watchdog_timeout_ms);
  detail::put_u16(p, (uint16_t)m.telemetry_period_ms);
  detail::put_u16(p, (uint16_t)m.duty_limit);
  return Configure::kSize;
}
// False (m untouched) unless len == Configure::kSize.
inline bool decode_payload(const uint8_t* in, uint8_t len, Configure& m) {
  if (len != Configure::kSize) return false;
  const uint8_t* p = in;
  m.watchdog_timeout_ms = (uint16_t)detail::get_u16(p);
  m.telemetry_period_ms = (uint16_t)detail::get_u16(p);
  m.duty_limit = (uint16_t)detail::get_u16(p);
  return true;
}

// Writes EmergencyStop::kSize bytes; returns the count.
inline uint8_t encode_payload(const EmergencyStop& m, uint8_t* out) {
  (void)m;
  (void)out;
  return EmergencyStop::kSize;
}
// False (m untouched) unless len == EmergencyStop::kSize.
inline bool decode_payload(const uint8_t* in, uint8_t len, EmergencyStop& m) {
  if (len != EmergencyStop::kSize) return false;
  (void)in;
  (void)m;
  return true;
}

// Writes ClearFault::kSize bytes; returns the count.
inline uint8_t encode_payload(const ClearFault& m, uint8_t* out) {
  (void)m;
  (void)out;
  return ClearFault::kSize;
}
// False (m untouched) unless len == ClearFault::kSize.
inline bool decode_payload(const uint8_t* in, uint8_t len, ClearFault& m) {
  if (len != ClearFault::kSize) return false;
  (void)in;
  (void)m;
  return true;
}

// Writes IdentifyReply::kSize bytes; returns the count.
inline uint8_t encode_payload(const IdentifyReply& m, uint8_t* out) {
  uint8_t* p = out;
  detail::put_u8(p, (uint8_t)m.protocol_major);
  detail::put_u8(p, (uint8_t)m.protocol_minor);
  detail::put_u32(p, (uint32_t)m.spec_hash);
  detail::put_u8(p, (uint8_t)m.firmware_major);
  detail::put_u8(p, (uint8_t)m.firmware_minor);
  detail::put_u8(p, (uint8_t)m.firmware_patch);
  detail::put_u32(p, (uint32_t)m.build_id);
  detail::put_u8(p, (uint8_t)m.channels);
  detail::put_u16(p, (uint16_t)m.pwm_frequency_hz);
  detail::put_u16(p, (uint16_t)m.pwm_top);
  detail::put_u16(p, (uint16_t)m.watchdog_timeout_ms);
  detail::put_u16(p, (uint16_t)m.telemetry_period_ms);
  detail::put_u16(p, (uint16_t)m.duty_limit);
  detail::put_u8(p, (uint8_t)m.reset_cause);
  return IdentifyReply::kSize;
}
// False (m untouched) unless len == IdentifyReply::kSize.
inline bool decode_payload(const uint8_t* in, uint8_t len, IdentifyReply& m) {
  if (len != IdentifyReply::kSize) return false;
  const uint8_t* p = in;
  m.protocol_major = (uint8_t)detail::get_u8(p);
  m.protocol_minor = (uint8_t)detail::get_u8(p);
  m.spec_hash = (uint32_t)detail::get_u32(p);
  m.firmware_major = (uint8_t)detail::get_u8(p);
  m.firmware_minor = (uint8_t)detail::get_u8(p);
  m.firmware_patch = (uint8_t)detail::get_u8(p);
  m.build_id = (uint32_t)detail::get_u32(p);
  m.channels = (uint8_t)detail::get_u8(p);
  m.pwm_frequency_hz = (uint16_t)detail::get_u16(p);
  m.pwm_top = (uint16_t)detail::get_u16(p);
  m.watchdog_timeout_ms = (uint16_t)detail::get_u16(p);
  m.telemetry_period_ms = (uint16_t)detail::get_u16(p);
  m.duty_limit = (uint16_t)detail::get_u16(p);
  m.reset_cause = (uint8_t)detail::get_u8(p);
  return true;
}

// Writes Telemetry::kSize bytes; returns the count.
inline uint8_t encode_payload(const Telemetry& m, uint8_t* out) {
  uint8_t* p = out;
  for (uint8_t i = 0; i < 5; ++i) detail::put_u16(p, (uint16_t)m.applied[i]);
  detail::put_u16(p, (uint16_t)m.faults);
  detail::put_u32(p, (uint32_t)m.good_frames);
  detail::put_u32(p, (uint32_t)m.crc_errors);
  detail::put_u32(p, (uint32_t)m.framing_errors);
  detail::put_u32(p, (uint32_t)m.unknown_messages);
  detail::put_u32(p, (uint32_t)m.overruns);
  detail::put_u32(p, (uint32_t)m.clamped);
  detail::put_u32(p, (uint32_t)m.tx_dropped);
  detail::put_u8(p, (uint8_t)m.last_seq);
  detail::put_u32(p, (uint32_t)m.uptime_ms);
  detail::put_u32(p, (uint32_t)m.worst_loop_us);
  detail::put_u32(p, (uint32_t)m.stale_commands);
  return Telemetry::kSize;
}
// False (m untouched) unless len == Telemetry::kSize.
inline bool decode_payload(const uint8_t* in, uint8_t len, Telemetry& m) {
  if (len != Telemetry::kSize) return false;
  const uint8_t* p = in;
  for (uint8_t i = 0; i < 5; ++i) m.applied[i] = (int16_t)detail::get_u16(p);
  m.faults = (uint16_t)detail::get_u16(p);
  m.good_frames = (uint32_t)detail::get_u32(p);
  m.crc_errors = (uint32_t)detail::get_u32(p);
  m.framing_errors = (uint32_t)detail::get_u32(p);
  m.unknown_messages = (uint32_t)detail::get_u32(p);
  m.overruns = (uint32_t)detail::get_u32(p);
  m.clamped = (uint32_t)detail::get_u32(p);
  m.tx_dropped = (uint32_t)detail::get_u32(p);
  m.last_seq = (uint8_t)detail::get_u8(p);
  m.uptime_ms = (uint32_t)detail::get_u32(p);
  m.worst_loop_us = (uint32_t)detail::get_u32(p);
  m.stale_commands = (uint32_t)detail::get_u32(p);
  return true;
}

// Writes DutiesAck::kSize bytes; returns the count.
inline uint8_t encode_payload(const DutiesAck& m, uint8_t* out) {
  uint8_t* p = out;
  detail::put_u8(p, (uint8_t)m.acked_seq);
  detail::put_u8(p, (uint8_t)m.clamped_mask);
  for (uint8_t i = 0; i < 5; ++i) detail::put_u16(p, (uint16_t)m.applied[i]);
  return DutiesAck::kSize;
}
// False (m untouched) unless len == DutiesAck::kSize.
inline bool decode_payload(const uint8_t* in, uint8_t len, DutiesAck& m) {
  if (len != DutiesAck::kSize) return false;
  const uint8_t* p = in;
  m.acked_seq = (uint8_t)detail::get_u8(p);
  m.clamped_mask = (uint8_t)detail::get_u8(p);
  for (uint8_t i = 0; i < 5; ++i) m.applied[i] = (int16_t)detail::get_u16(p);
  return true;
}

// Writes ConfigureAck::kSize bytes; returns the count.
inline uint8_t encode_payload(const ConfigureAck& m, uint8_t* out) {
  uint8_t* p = out;
  detail::put_u16(p, (uint16_t)m.watchdog_timeout_ms);
  detail::put_u16(p, (uint16_t)m.telemetry_period_ms);
  detail::put_u16(p, (uint16_t)m.duty_limit);
  return ConfigureAck::kSize;
}
// False (m untouched) unless len == ConfigureAck::kSize.
inline bool decode_payload(const uint8_t* in, uint8_t len, ConfigureAck& m) {
  if (len != ConfigureAck::kSize) return false;
  const uint8_t* p = in;
  m.watchdog_timeout_ms = (uint16_t)detail::get_u16(p);
  m.telemetry_period_ms = (uint16_t)detail::get_u16(p);
  m.duty_limit = (uint16_t)detail::get_u16(p);
  return true;
}

// Writes Ack::kSize bytes; returns the count.
inline uint8_t encode_payload(const Ack& m, uint8_t* out) {
  uint8_t* p = out;
  detail::put_u8(p, (uint8_t)m.acked_id);
  detail::put_u8(p, (uint8_t)m.acked_seq);
  detail::put_u16(p, (uint16_t)m.faults);
  return Ack::kSize;
}
// False (m untouched) unless len == Ack::kSize.
inline bool decode_payload(const uint8_t* in, uint8_t len, Ack& m) {
  if (len != Ack::kSize) return false;
  const uint8_t* p = in;
  m.acked_id = (uint8_t)detail::get_u8(p);
  m.acked_seq = (uint8_t)detail::get_u8(p);
  m.faults = (uint16_t)detail::get_u16(p);
  return true;
}

// Writes Nak::kSize bytes; returns the count.
inline uint8_t encode_payload(const Nak& m, uint8_t* out) {
  uint8_t* p = out;
  detail::put_u8(p, (uint8_t)m.code);
  detail::put_u8(p, (uint8_t)m.refers_id);
  detail::put_u8(p, (uint8_t)m.refers_seq);
  return Nak::kSize;
}
// False (m untouched) unless len == Nak::kSize.
inline bool decode_payload(const uint8_t* in, uint8_t len, Nak& m) {
  if (len != Nak::kSize) return false;
  const uint8_t* p = in;
  m.code = (uint8_t)detail::get_u8(p);
  m.refers_id = (uint8_t)detail::get_u8(p);
  m.refers_seq = (uint8_t)detail::get_u8(p);
  return true;
}

// Payload size of a known message id, or -1 for an unknown id.
inline int16_t payload_size(uint8_t id) {
  switch (id) {
    case Identify::kId: return Identify::kSize;
    case SetDuties::kId: return SetDuties::kSize;
    case RequestTelemetry::kId: return RequestTelemetry::kSize;
    case Configure::kId: return Configure::kSize;
    case EmergencyStop::kId: return EmergencyStop::kSize;
    case ClearFault::kId: return ClearFault::kSize;
    case IdentifyReply::kId: return IdentifyReply::kSize;
    case Telemetry::kId: return Telemetry::kSize;
    case DutiesAck::kId: return DutiesAck::kSize;
    case ConfigureAck::kId: return ConfigureAck::kSize;
    case Ack::kId: return Ack::kSize;
    case Nak::kId: return Nak::kSize;
    default: return -1;
  }
}

}  // namespace proto
}  // namespace pentabot
