// The portable firmware core: protocol dispatch, duty clamping, communication watchdog, telemetry.
// No Arduino.h, no registers, no heap: the same code runs on the AVR, in the emulator and in tests.
#pragma once
#include <stdint.h>

#include "frame.h"
#include "hal.h"
#include "protocol_gen.h"

namespace pentabot {

static_assert(kChannels == proto::kChannels, "hal.h and spec.yaml disagree on the channel count");
static_assert(kPwmTop == proto::kPwmTop, "hal.h and spec.yaml disagree on PWM TOP");

// Behaviour (spec.yaml has the wire details):
//  - begin(): every coil off before anything else; defaults from the spec.
//  - set_duties: clamped to the duty limit (each clamped value counted), applied, answered by
//    duties_ack; arms the communication watchdog. Refused with nak(in_fault) while a fault is
//    latched, and with nak(stale_seq) (counted) when its seq is not newer than the last
//    applied one while the watchdog is armed.
//  - watchdog: armed by the first accepted set_duties; if no valid set_duties follows within
//    the timeout, every coil goes off and comm_timeout is latched until clear_fault. The HAL's
//    cut-off (the board's timer interrupt) enforces the same deadline without the main loop.
//  - emergency_stop: coils off, emergency_stop latched. clear_fault: faults cleared, coils stay
//    off and the watchdog disarmed until the next set_duties.
//  - telemetry: on request_telemetry and whenever telemetry_period_ms passed since the last
//    telemetry frame (0 = never on its own).
//  - TX never blocks: a frame without room is dropped and counted (tx_dropped).
//
// H is the hardware layer: anything with Hal's member functions. Native builds (tests, the
// emulator, the fuzzer) use Core = BasicCore<Hal>, virtual calls into a test or emulator HAL;
// the board instantiates BasicCore<AvrHal> on a HAL of plain inline functions, so the hot path
// (every set_duties) has no virtual dispatch and LTO inlines the register writes.
// Definitions: core_impl.h (included by core.cpp for Core and by the board for its own).
template <class H>
class BasicCore {
 public:
  explicit BasicCore(H& hal);
  void begin(uint8_t reset_cause_flags);  // all coils off first, state init
  // The main loop drains the RX ring into this (inline: it runs for every received byte).
  __attribute__((always_inline)) void feed_byte(uint8_t b) {
    if (decoder_.feed(b)) dispatch();
  }
  // The same over a receive ring (FrameDecoder::feed_run: from ring[tail] up to head, at most
  // `budget` bytes, through the first 0x00, which is dispatched if valid). Returns true when
  // a frame ended (tail is past its 0x00).
  template <class Ring>
  __attribute__((always_inline)) bool feed_ring(const Ring& ring, uint8_t& tail, uint8_t head, uint8_t budget) {
    const uint8_t r = decoder_.feed_run(ring, tail, head, budget);
    if (r == FrameDecoder::kFrameValid) dispatch();
    return r != FrameDecoder::kNoFrameEnd;
  }
  void poll();                            // comm watchdog, telemetry schedule; every loop
  void note_loop_time_us(uint32_t us);    // board reports each loop's duration
  void note_rx_overrun();                 // one receive overrun event (a run of lost bytes)
  bool healthy() const;                   // main loop feeds the hardware WDT only when true
  // Milliseconds until poll() has something to do (the watchdog's trip, the next periodic
  // telemetry) as of now_ms; 0xFFFFFFFF if nothing is scheduled. Lets a host-side loop (the
  // emulator) sleep until then instead of polling.
  uint32_t ms_until_due(uint32_t now_ms) const;

  // accessors for tests/emulator
  int16_t applied(uint8_t ch) const { return ch < kChannels ? applied_[ch] : 0; }
  uint16_t faults() const { return faults_; }
  uint16_t watchdog_timeout_ms() const { return watchdog_timeout_ms_; }
  uint16_t telemetry_period_ms() const { return telemetry_period_ms_; }
  uint16_t duty_limit() const { return duty_limit_; }
  bool armed() const { return armed_; }
  proto::Telemetry telemetry() const;  // the telemetry frame's content as of now
  // Emulator only: answer identify as firmware built from another spec would, so tests can
  // check that a host refuses it. The AVR build never calls this.
  void report_as(uint8_t major, uint8_t minor, uint32_t spec_hash) {
    reported_major_ = major;
    reported_minor_ = minor;
    reported_hash_ = spec_hash;
  }
  const FrameCounters& frame_counters() const { return decoder_.counters(); }

 private:
  void dispatch();
  void on_set_duties(const proto::SetDuties& m, uint8_t seq);
  bool seq_is_stale(uint8_t seq) const;
  void sync_cutoff();
  void on_configure(const proto::Configure& m, uint8_t seq);
  void trip(uint16_t fault_flag);
  void all_off();
  __attribute__((always_inline)) void apply(uint8_t ch, int16_t duty);
  // set_duties' clamp + apply + ack for channels Ch.. (recursion: one unrolled copy each).
  template <uint8_t Ch>
  struct ChannelTag {};
  template <uint8_t Ch>
  __attribute__((always_inline)) void set_duties_from(ChannelTag<Ch>, const proto::SetDuties& m, int16_t lim,
                                                      proto::DutiesAck& ack);
  void set_duties_from(ChannelTag<kChannels>, const proto::SetDuties&, int16_t, proto::DutiesAck&) {}
  void send_telemetry();
  void send_nak(uint8_t code, uint8_t id, uint8_t seq);
  template <class M>
  void send(const M& m);

  H& hal_;
  FrameDecoder decoder_;
  int16_t applied_[kChannels];
  uint16_t faults_ = 0;
  uint8_t reset_cause_ = 0;
  uint16_t watchdog_timeout_ms_ = proto::kDefaultWatchdogTimeoutMs;
  uint16_t telemetry_period_ms_ = proto::kDefaultTelemetryPeriodMs;
  uint16_t duty_limit_ = kPwmTop;
  bool armed_ = false;
  bool seq_checked_ = false;  // a set_duties was applied since the last (re)start of the check
  uint8_t last_applied_seq_ = 0;
  uint32_t boot_ms_ = 0;
  uint32_t last_command_ms_ = 0;
  uint32_t last_telemetry_ms_ = 0;
  uint32_t worst_loop_us_ = 0;
  uint32_t stale_commands_ = 0;
  uint32_t unknown_messages_ = 0;
  uint32_t overruns_ = 0;
  uint32_t clamped_ = 0;
  uint32_t tx_dropped_ = 0;
  uint8_t last_seq_ = 0;
  uint8_t tx_seq_ = 0;
  uint8_t reported_major_ = proto::kVersionMajor;
  uint8_t reported_minor_ = proto::kVersionMinor;
  uint32_t reported_hash_ = proto::kSpecHash;
};

using Core = BasicCore<Hal>;
extern template class BasicCore<Hal>;  // instantiated once, in core.cpp

}  // namespace pentabot
