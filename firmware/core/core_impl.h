// The portable core's definitions (templates on the HAL, see core.h): every state change that can
// energize a coil goes through apply().
#pragma once
#include "core.h"
#include "version.h"

namespace pentabot {

template <class H>
BasicCore<H>::BasicCore(H& hal) : hal_(hal) {
  for (uint8_t ch = 0; ch < kChannels; ++ch) applied_[ch] = 0;
}

template <class H>
void BasicCore<H>::begin(uint8_t reset_cause_flags) {
  // Coils off before anything else, unconditionally (the HAL may hold stale register values).
  hal_.disarm_cutoff();
  for (uint8_t ch = 0; ch < kChannels; ++ch) {
    applied_[ch] = 0;
    hal_.set_channel(ch, 0, false);
  }
  hal_.take_cutoff_fired();  // a cut-off from before this start is not this start's fault
  decoder_ = FrameDecoder();
  faults_ = 0;
  reset_cause_ = reset_cause_flags;
  watchdog_timeout_ms_ = proto::kDefaultWatchdogTimeoutMs;
  telemetry_period_ms_ = proto::kDefaultTelemetryPeriodMs;
  duty_limit_ = kPwmTop;
  armed_ = false;
  seq_checked_ = false;
  last_applied_seq_ = 0;
  const uint32_t now = hal_.millis();
  boot_ms_ = last_command_ms_ = last_telemetry_ms_ = now;
  worst_loop_us_ = 0;
  unknown_messages_ = overruns_ = clamped_ = tx_dropped_ = stale_commands_ = 0;
  last_seq_ = tx_seq_ = 0;
}

template <class H>
inline void BasicCore<H>::apply(uint8_t ch, int16_t duty) {
  if (applied_[ch] == duty) return;
  applied_[ch] = duty;
  const bool reverse = duty < 0;
  hal_.set_channel(ch, (uint16_t)(reverse ? -duty : duty), reverse);
}

template <class H>
void BasicCore<H>::all_off() {
  for (uint8_t ch = 0; ch < kChannels; ++ch) apply(ch, 0);
}

template <class H>
void BasicCore<H>::trip(uint16_t fault_flag) {
  hal_.disarm_cutoff();
  all_off();
  faults_ |= fault_flag;
  armed_ = false;
  seq_checked_ = false;
}

// The HAL's cut-off already switched the coils off on its own: latch what it did.
template <class H>
void BasicCore<H>::sync_cutoff() {
  if (hal_.take_cutoff_fired()) trip(proto::fault_flags::kCommTimeout);
}

template <class H>
void BasicCore<H>::poll() {
  sync_cutoff();
  // Whole milliseconds, no division: a command at m ms trips once millis() - m exceeds the
  // timeout, i.e. between timeout and timeout + 1 ms after it arrived.
  const uint32_t now = hal_.millis();
  if (armed_ && now - last_command_ms_ > watchdog_timeout_ms_) trip(proto::fault_flags::kCommTimeout);
  if (telemetry_period_ms_ != 0 && now - last_telemetry_ms_ >= telemetry_period_ms_) send_telemetry();
}

template <class H>
uint32_t BasicCore<H>::ms_until_due(uint32_t now_ms) const {
  uint32_t due = 0xFFFFFFFFUL;
  if (armed_) {  // poll() trips once now - last > timeout, i.e. at last + timeout + 1
    const uint32_t since = now_ms - last_command_ms_;
    const uint32_t at = (uint32_t)watchdog_timeout_ms_ + 1;
    due = since >= at ? 0 : at - since;
  }
  if (telemetry_period_ms_ != 0) {
    const uint32_t since = now_ms - last_telemetry_ms_;
    const uint32_t left = since >= telemetry_period_ms_ ? 0 : telemetry_period_ms_ - since;
    if (left < due) due = left;
  }
  return due;
}

template <class H>
void BasicCore<H>::note_loop_time_us(uint32_t us) {
  if (us > worst_loop_us_) worst_loop_us_ = us;
  // A pass this long means the watchdog could not have switched the coils off in time.
  if (armed_ && us >= (uint32_t)watchdog_timeout_ms_ * 1000UL) trip(proto::fault_flags::kLoopOverrun);
}

template <class H>
void BasicCore<H>::note_rx_overrun() { ++overruns_; }

template <class H>
bool BasicCore<H>::healthy() const {
  for (uint8_t ch = 0; ch < kChannels; ++ch) {
    const int16_t d = applied_[ch];
    if (d > (int16_t)duty_limit_ || d < -(int16_t)duty_limit_) return false;
    if (faults_ != 0 && d != 0) return false;
  }
  return (faults_ & proto::fault_flags::kInternal) == 0;
}

template <class H>
void BasicCore<H>::dispatch() {
  const uint8_t id = decoder_.id(), seq = decoder_.seq(), len = decoder_.payload_len();
  const uint8_t* p = decoder_.payload();
  last_seq_ = seq;
  const int16_t expected = (id < 0x80) ? proto::payload_size(id) : -1;
  if (expected < 0) {
    ++unknown_messages_;
    send_nak(proto::nak_code::kUnknownMessage, id, seq);
    return;
  }
  if (expected != len) {
    ++unknown_messages_;
    send_nak(proto::nak_code::kBadLength, id, seq);
    return;
  }
  switch (id) {
    case proto::Identify::kId: {
      seq_checked_ = false;  // a (new) host starts its own sequence
      proto::IdentifyReply r;
      r.protocol_major = reported_major_;
      r.protocol_minor = reported_minor_;
      r.spec_hash = reported_hash_;
      r.firmware_major = PENTABOT_FW_MAJOR;
      r.firmware_minor = PENTABOT_FW_MINOR;
      r.firmware_patch = PENTABOT_FW_PATCH;
      r.build_id = (uint32_t)(PENTABOT_BUILD_ID);
      r.channels = kChannels;
      r.pwm_frequency_hz = proto::kPwmFrequencyHz;
      r.pwm_top = kPwmTop;
      r.watchdog_timeout_ms = watchdog_timeout_ms_;
      r.telemetry_period_ms = telemetry_period_ms_;
      r.duty_limit = duty_limit_;
      r.reset_cause = reset_cause_;
      send(r);
      break;
    }
    case proto::SetDuties::kId: {
      proto::SetDuties m;
      proto::decode_payload(p, len, m);
      on_set_duties(m, seq);
      break;
    }
    case proto::RequestTelemetry::kId:
      send_telemetry();
      break;
    case proto::Configure::kId: {
      proto::Configure m;
      proto::decode_payload(p, len, m);
      on_configure(m, seq);
      break;
    }
    case proto::EmergencyStop::kId:
    case proto::ClearFault::kId: {
      if (id == proto::EmergencyStop::kId) {
        trip(proto::fault_flags::kEmergencyStop);
      } else {
        // Coils off and both watchdogs disarmed until the next set_duties (the spec): a
        // clear_fault while driving must not leave coils on with no watchdog, nor the HAL's
        // cut-off armed to fire later and latch a fault the host did not cause.
        hal_.disarm_cutoff();
        hal_.take_cutoff_fired();
        all_off();
        faults_ = 0;
        armed_ = false;
        seq_checked_ = false;
      }
      proto::Ack a;
      a.acked_id = id;
      a.acked_seq = seq;
      a.faults = faults_;
      send(a);
      break;
    }
    default:  // a host->board id listed in the spec but not handled here: refuse, never ignore
      ++unknown_messages_;
      send_nak(proto::nak_code::kUnknownMessage, id, seq);
      break;
  }
}

// (seq - last) mod 256 in 1..127 is newer; 0 (a repeat) and 128..255 (older) are stale.
template <class H>
bool BasicCore<H>::seq_is_stale(uint8_t seq) const {
  return seq_checked_ && (uint8_t)(seq - last_applied_seq_ - 1) >= 127;
}

template <class H>
void BasicCore<H>::on_set_duties(const proto::SetDuties& m, uint8_t seq) {
  sync_cutoff();
  if (faults_ != 0) {
    send_nak(proto::nak_code::kInFault, proto::SetDuties::kId, seq);
    return;
  }
  if (seq_is_stale(seq)) {
    ++stale_commands_;
    send_nak(proto::nak_code::kStaleSeq, proto::SetDuties::kId, seq);
    return;
  }
  const uint32_t now = hal_.millis();
  // Arm before applying, so the cut-off never runs on the previous deadline meanwhile.
  if (!hal_.arm_cutoff(now + watchdog_timeout_ms_ + 1)) {
    trip(proto::fault_flags::kCommTimeout);  // it fired just now: this command came too late
    send_nak(proto::nak_code::kInFault, proto::SetDuties::kId, seq);
    return;
  }
  proto::DutiesAck ack;
  ack.acked_seq = seq;
  ack.clamped_mask = 0;
  // Unrolled (a constant channel in each copy): the board's HAL then writes that channel's
  // registers directly, without a call or a switch on the channel.
  set_duties_from(ChannelTag<0>(), m, (int16_t)duty_limit_, ack);
  armed_ = true;
  seq_checked_ = true;
  last_applied_seq_ = seq;
  last_command_ms_ = now;
  send(ack);
}

template <class H>
template <uint8_t Ch>
inline void BasicCore<H>::set_duties_from(ChannelTag<Ch>, const proto::SetDuties& m, int16_t lim, proto::DutiesAck& ack) {
  int16_t d = m.duties[Ch];
  if (d > lim || d < -lim) {
    d = d > 0 ? lim : (int16_t)-lim;
    ++clamped_;
    ack.clamped_mask |= (uint8_t)(1u << Ch);
  }
  apply(Ch, d);
  ack.applied[Ch] = d;
  set_duties_from(ChannelTag<Ch + 1>(), m, lim, ack);
}

template <class H>
void BasicCore<H>::on_configure(const proto::Configure& m, uint8_t seq) {
  if (m.watchdog_timeout_ms < proto::kMinWatchdogTimeoutMs || m.watchdog_timeout_ms > proto::kMaxWatchdogTimeoutMs ||
      m.telemetry_period_ms > proto::kMaxTelemetryPeriodMs || m.duty_limit > kPwmTop) {
    send_nak(proto::nak_code::kBadValue, proto::Configure::kId, seq);
    return;
  }
  watchdog_timeout_ms_ = m.watchdog_timeout_ms;
  telemetry_period_ms_ = m.telemetry_period_ms;
  duty_limit_ = m.duty_limit;
  const int16_t lim = (int16_t)duty_limit_;
  for (uint8_t ch = 0; ch < kChannels; ++ch) {  // a lower limit takes effect at once
    if (applied_[ch] > lim) apply(ch, lim);
    if (applied_[ch] < -lim) apply(ch, (int16_t)-lim);
  }
  proto::ConfigureAck a;
  a.watchdog_timeout_ms = watchdog_timeout_ms_;
  a.telemetry_period_ms = telemetry_period_ms_;
  a.duty_limit = duty_limit_;
  send(a);
}

template <class H>
proto::Telemetry BasicCore<H>::telemetry() const {
  proto::Telemetry t;
  for (uint8_t ch = 0; ch < kChannels; ++ch) t.applied[ch] = applied_[ch];
  const FrameCounters& fc = decoder_.counters();
  t.faults = faults_;
  t.good_frames = fc.good_frames;
  t.crc_errors = fc.crc_errors;
  t.framing_errors = fc.framing_errors;
  t.unknown_messages = unknown_messages_;
  t.overruns = overruns_;
  t.clamped = clamped_;
  t.tx_dropped = tx_dropped_;
  t.last_seq = last_seq_;
  t.uptime_ms = hal_.millis() - boot_ms_;
  t.worst_loop_us = worst_loop_us_;
  t.stale_commands = stale_commands_;
  return t;
}

template <class H>
void BasicCore<H>::send_telemetry() {
  last_telemetry_ms_ = hal_.millis();
  send(telemetry());
}

template <class H>
void BasicCore<H>::send_nak(uint8_t code, uint8_t id, uint8_t seq) {
  proto::Nak n;
  n.code = code;
  n.refers_id = id;
  n.refers_seq = seq;
  send(n);
}

template <class H>
template <class M>
void BasicCore<H>::send(const M& m) {
  static_assert(frame_bytes(M::kSize) <= proto::kMaxFrameBytes, "spec.yaml's frame limit");
  uint8_t payload[M::kSize > 0 ? M::kSize : 1];
  proto::encode_payload(m, payload);
  if (!hal_.tx_frame(M::kId, tx_seq_, payload, M::kSize)) {
    ++tx_dropped_;
    return;
  }
  ++tx_seq_;
}

}  // namespace pentabot
