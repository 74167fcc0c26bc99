// Native unit tests of the portable core: framing, golden frames, dispatch, clamping, watchdog, faults.
#include <stdint.h>

#include <algorithm>
#include <cstdio>
#include <vector>

#include "core.h"   // firmware/core (-I)
#include "frame.h"
#include "check.h"  // firmware/tests (-I)
#include "fake_hal.h"

using namespace pentabot;

namespace {

template <class M>
std::vector<uint8_t> frame_of(const M& m, uint8_t seq) {
  uint8_t buf[proto::kMaxFrameBytes];
  const uint8_t n = encode_message(m, seq, buf, sizeof buf);
  return std::vector<uint8_t>(buf, buf + n);
}

void feed(Core& core, const std::vector<uint8_t>& bytes) {
  for (uint8_t b : bytes) core.feed_byte(b);
}

template <class M>
void send(Core& core, const M& m, uint8_t seq) {
  feed(core, frame_of(m, seq));
}

proto::SetDuties duties(int16_t a, int16_t b, int16_t c = 0, int16_t d = 0, int16_t e = 0) {
  proto::SetDuties m;
  m.duties[0] = a;
  m.duties[1] = b;
  m.duties[2] = c;
  m.duties[3] = d;
  m.duties[4] = e;
  return m;
}

template <class M>
bool reply_as(const Reply& r, M& m) {
  return r.id == M::kId && proto::decode_payload(r.payload, r.len, m);
}

// The last reply of type M in replies, decoded; false if there is none.
template <class M>
bool last_of(const std::vector<Reply>& replies, M& m) {
  for (size_t i = replies.size(); i-- > 0;)
    if (reply_as(replies[i], m)) return true;
  return false;
}

struct Rig {
  FakeHal hal;
  Core core{hal};
  Rig() {
    hal.now_us = 1000;
    core.begin(proto::reset_cause::kPowerOn);
  }
  void advance_ms(uint32_t ms) {  // the main loop polls every 100 us
    for (uint32_t i = 0; i < ms * 10; ++i) {
      hal.now_us += 100;
      hal.isr_tick();
      core.poll();
    }
  }
};

// ---------------------------------------------------------------- golden frames

template <class M>
void check_golden(const char* name, uint8_t seq, const uint8_t* bytes, size_t n, const M& fields) {
  // The C++ encoder must produce the golden bytes from the golden field values ...
  std::vector<uint8_t> mine = frame_of(fields, seq);
  const bool same = mine.size() == n && std::equal(mine.begin(), mine.end(), bytes);
  if (!same) std::printf("  golden %s: C++ encoding differs\n", name);
  CHECK(same);
  // ... and the C++ decoder must accept the golden bytes as exactly that message.
  FrameDecoder dec;
  int frames = 0;
  for (size_t i = 0; i < n; ++i) {
    if (dec.feed(bytes[i])) {
      ++frames;
      CHECK_EQ(dec.id(), M::kId);
      CHECK_EQ(dec.seq(), seq);
      M decoded;
      CHECK(proto::decode_payload(dec.payload(), dec.payload_len(), decoded));
      uint8_t again[M::kSize > 0 ? M::kSize : 1] = {}, expect[M::kSize > 0 ? M::kSize : 1] = {};
      proto::encode_payload(decoded, again);
      proto::encode_payload(fields, expect);
      CHECK(std::equal(again, again + M::kSize, expect));
    }
  }
  CHECK_EQ(frames, 1);
}

#define UNPAREN(...) __VA_ARGS__
#define GOLDEN(T, seq, name, bytes, fields)                  \
  {                                                          \
    static const uint8_t b[] = UNPAREN bytes;                \
    check_golden<T>(name, seq, b, sizeof b, UNPAREN fields); \
    ++count;                                                 \
  }

}  // namespace

TEST(golden_frames_encode_and_decode_byte_for_byte) {
  int count = 0;
#include "golden_frames.inc"
  CHECK(count >= 11);
}

// ---------------------------------------------------------------- framing

TEST(crc16_matches_the_named_algorithm) {
  const uint8_t s[] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
  CHECK_EQ(crc16(s, sizeof s), proto::kCrcCheck);
}

TEST(decoder_resyncs_after_garbage) {
  FrameDecoder dec;
  const uint8_t garbage[] = {0x13, 0x37, 0xFF, 0x02, 0x00, 0x05, 0x01, 0x00, 0x42};
  for (uint8_t b : garbage) CHECK(!dec.feed(b));
  dec.feed(0);  // flush the half frame ("0x42")
  int got = 0;
  for (uint8_t b : frame_of(duties(5, -5), 9)) got += dec.feed(b);
  CHECK_EQ(got, 1);
  CHECK_EQ(dec.seq(), 9);
  CHECK(dec.counters().framing_errors >= 1);
}

TEST(overlong_frame_is_dropped_and_counted) {
  FrameDecoder dec;
  for (int i = 0; i < 200; ++i) CHECK(!dec.feed(0x11));
  CHECK(!dec.feed(0));
  CHECK_EQ(dec.counters().framing_errors, 1);
  int got = 0;
  for (uint8_t b : frame_of(proto::Identify{}, 3)) got += dec.feed(b);
  CHECK_EQ(got, 1);
}

TEST(no_single_bit_flip_is_accepted) {
  const std::vector<uint8_t> good = frame_of(duties(1999, -1999, 7, 0, -300), 77);
  int accepted = 0;
  for (size_t i = 0; i + 1 < good.size(); ++i) {
    for (int bit = 0; bit < 8; ++bit) {
      FrameDecoder dec;
      std::vector<uint8_t> bad = good;
      bad[i] ^= (uint8_t)(1u << bit);
      for (uint8_t b : bad) accepted += dec.feed(b);
    }
  }
  CHECK_EQ(accepted, 0);
}

TEST(crc_error_is_counted) {
  FrameDecoder dec;
  std::vector<uint8_t> f = frame_of(duties(1, 2), 1);
  f[3] ^= 0x40;
  for (uint8_t b : f) CHECK(!dec.feed(b));
  CHECK_EQ(dec.counters().crc_errors + dec.counters().framing_errors, 1);
}

// ---------------------------------------------------------------- core behaviour

TEST(begin_turns_every_coil_off) {
  FakeHal hal;
  for (auto& c : hal.channel) c = 1234;
  Core core(hal);
  core.begin(0);
  for (uint8_t ch = 0; ch < kChannels; ++ch) {
    CHECK_EQ(hal.channel[ch], 0);
    CHECK_EQ(core.applied(ch), 0);
  }
  CHECK(hal.set_calls >= kChannels);
  CHECK(core.healthy());
}

TEST(identify_reports_spec_and_settings) {
  Rig r;
  send(r.core, proto::Identify{}, 17);
  proto::IdentifyReply id;
  CHECK(last_of(take_replies(r.hal), id));
  CHECK_EQ(id.protocol_major, proto::kVersionMajor);
  CHECK_EQ(id.spec_hash, proto::kSpecHash);
  CHECK_EQ(id.channels, 5);
  CHECK_EQ(id.pwm_top, 2000);
  CHECK_EQ(id.pwm_frequency_hz, 1000);
  CHECK_EQ(id.watchdog_timeout_ms, 100);
  CHECK_EQ(id.reset_cause, proto::reset_cause::kPowerOn);
}

TEST(set_duties_applies_signed_counts_and_replies_with_duties_ack) {
  Rig r;
  send(r.core, duties(1000, -500, 0, 2000, -2000), 5);
  CHECK_EQ(r.hal.channel[0], 1000);
  CHECK_EQ(r.hal.channel[1], -500);
  CHECK_EQ(r.hal.channel[3], 2000);  // full drive: every tick of the period
  CHECK_EQ(r.hal.channel[4], -2000);
  CHECK_EQ(r.core.applied(1), -500);
  const std::vector<Reply> replies = take_replies(r.hal);
  CHECK_EQ(replies.size(), 1u);  // the short ack only: no telemetry per command
  proto::DutiesAck a;
  CHECK(last_of(replies, a));
  CHECK_EQ(a.acked_seq, 5);
  CHECK_EQ(a.clamped_mask, 0);
  CHECK_EQ(a.applied[0], 1000);
  CHECK_EQ(a.applied[1], -500);
  CHECK_EQ(a.applied[4], -2000);
  proto::Telemetry t = r.core.telemetry();
  CHECK_EQ(t.last_seq, 5);
  CHECK_EQ(t.good_frames, 1);
  CHECK_EQ(t.clamped, 0);
  CHECK_EQ(t.faults, 0);
}

TEST(out_of_range_duties_are_clamped_and_counted) {
  Rig r;
  send(r.core, duties(32767, -32768, 2001, -2001, 5), 1);
  CHECK_EQ(r.core.applied(0), 2000);
  CHECK_EQ(r.core.applied(1), -2000);
  CHECK_EQ(r.core.applied(2), 2000);
  CHECK_EQ(r.core.applied(3), -2000);
  CHECK_EQ(r.core.applied(4), 5);
  CHECK_EQ(r.core.telemetry().clamped, 4);
  proto::DutiesAck a;
  CHECK(last_of(take_replies(r.hal), a));
  CHECK_EQ(a.clamped_mask, 0x0F);
  CHECK_EQ(a.applied[2], 2000);
}

TEST(stale_or_repeated_seq_is_refused_and_counted) {
  Rig r;
  send(r.core, duties(100, 0), 10);
  send(r.core, duties(200, 0), 12);  // a gap is fine: newer
  CHECK_EQ(r.core.applied(0), 200);
  take_replies(r.hal);
  const uint8_t stale[] = {12, 11, 10, 200, 141};  // repeat, older, far older ((seq-12) mod 256 >= 128)
  for (uint8_t seq : stale) {
    send(r.core, duties(1500, 0), seq);
    CHECK_EQ(r.core.applied(0), 200);
    proto::Nak nak;
    CHECK(last_of(take_replies(r.hal), nak));
    CHECK_EQ(nak.code, proto::nak_code::kStaleSeq);
    CHECK_EQ(nak.refers_seq, seq);
  }
  CHECK_EQ(r.core.telemetry().stale_commands, 5);
  send(r.core, duties(300, 0), 139);  // (139 - 12) = 127: the newest still accepted
  CHECK_EQ(r.core.applied(0), 300);
  for (int i = 0; i < 300; ++i) send(r.core, duties((int16_t)i, 0), (uint8_t)(140 + i));  // wraps through 255 -> 0
  CHECK_EQ(r.core.applied(0), 299);
  CHECK_EQ(r.core.telemetry().stale_commands, 5);
}

TEST(seq_check_restarts_after_identify_and_clear_fault) {
  Rig r;
  send(r.core, duties(100, 0), 50);
  send(r.core, proto::Identify{}, 51);  // a new host's handshake: its sequence starts anywhere
  send(r.core, duties(400, 0), 3);
  CHECK_EQ(r.core.applied(0), 400);
  send(r.core, proto::EmergencyStop{}, 4);
  send(r.core, proto::ClearFault{}, 5);
  send(r.core, duties(500, 0), 1);  // older than 3, but the check restarted with clear_fault
  CHECK_EQ(r.core.applied(0), 500);
  CHECK_EQ(r.core.telemetry().stale_commands, 0);
}

TEST(configure_sets_duty_limit_and_rejects_bad_values) {
  Rig r;
  send(r.core, duties(1500, -1500), 1);
  proto::Configure c{250, 0, 1000};
  send(r.core, c, 2);
  CHECK_EQ(r.core.applied(0), 1000);  // a lower limit takes effect at once
  CHECK_EQ(r.core.applied(1), -1000);
  proto::ConfigureAck ack;
  CHECK(last_of(take_replies(r.hal), ack));
  CHECK_EQ(ack.watchdog_timeout_ms, 250);
  CHECK_EQ(ack.duty_limit, 1000);
  send(r.core, duties(1200, 10), 3);
  CHECK_EQ(r.core.applied(0), 1000);
  CHECK_EQ(r.core.applied(1), 10);
  take_replies(r.hal);
  const proto::Configure bad[] = {{5, 20, 2000}, {3000, 20, 2000}, {100, 2000, 2000}, {100, 20, 2001}};
  for (const auto& b : bad) {
    send(r.core, b, 4);
    proto::Nak nak;
    CHECK(last_of(take_replies(r.hal), nak));
    CHECK_EQ(nak.code, proto::nak_code::kBadValue);
    CHECK_EQ(nak.refers_seq, 4);
    CHECK_EQ(r.core.watchdog_timeout_ms(), 250);  // nothing changed
    CHECK_EQ(r.core.duty_limit(), 1000);
  }
}

TEST(watchdog_turns_coils_off_and_latches_until_clear_fault) {
  Rig r;
  send(r.core, duties(800, -800), 1);
  r.advance_ms(99);
  CHECK_EQ(r.core.applied(0), 800);  // still inside the 100 ms timeout
  CHECK_EQ(r.core.faults(), 0);
  r.advance_ms(2);
  CHECK_EQ(r.core.applied(0), 0);
  CHECK_EQ(r.hal.channel[1], 0);
  CHECK_EQ(r.core.faults(), proto::fault_flags::kCommTimeout);
  take_replies(r.hal);
  send(r.core, duties(800, -800), 2);  // refused while in fault
  CHECK_EQ(r.core.applied(0), 0);
  proto::Nak nak;
  CHECK(last_of(take_replies(r.hal), nak));
  CHECK_EQ(nak.code, proto::nak_code::kInFault);
  CHECK_EQ(nak.refers_seq, 2);
  r.advance_ms(500);
  proto::Telemetry t;
  CHECK(last_of(take_replies(r.hal), t));  // fault still reported
  CHECK_EQ(t.faults, proto::fault_flags::kCommTimeout);
  send(r.core, proto::ClearFault{}, 3);
  proto::Ack ack;
  CHECK(last_of(take_replies(r.hal), ack));
  CHECK_EQ(ack.acked_id, proto::ClearFault::kId);
  CHECK_EQ(ack.faults, 0);
  CHECK_EQ(r.core.applied(0), 0);  // clearing does not re-energize
  r.advance_ms(300);               // disarmed: no new fault without a command
  CHECK_EQ(r.core.faults(), 0);
  send(r.core, duties(300, 0), 4);
  CHECK_EQ(r.core.applied(0), 300);
}

TEST(watchdog_is_fed_by_every_set_duties) {
  Rig r;
  for (int i = 0; i < 20; ++i) {
    send(r.core, duties(100, 100), (uint8_t)i);
    r.advance_ms(60);
  }
  CHECK_EQ(r.core.faults(), 0);
  CHECK_EQ(r.core.applied(0), 100);
}

TEST(watchdog_survives_millis_wrap) {
  FakeHal hal;
  hal.now_us = (0x100000000ULL - 30) * 1000;  // 30 ms before the 32-bit millisecond wrap
  Core core(hal);
  core.begin(0);
  send(core, duties(100, 0), 1);
  for (int i = 0; i < 100; ++i) {
    hal.now_us += 1000;
    core.poll();
  }
  CHECK_EQ(core.applied(0), 100);
  hal.now_us += 1000;
  core.poll();
  CHECK_EQ(core.applied(0), 0);
  CHECK_EQ(core.telemetry().uptime_ms, 101);
}

TEST(cutoff_is_armed_with_the_watchdog_deadline_and_latched_when_it_fires) {
  Rig r;  // t = 1 ms
  send(r.core, duties(800, -800), 1);
  CHECK(r.hal.cutoff_armed);
  CHECK_EQ(r.hal.cutoff_deadline_ms, 1 + 100 + 1);
  // The main loop hangs: only the interrupt runs. It cuts the coils at the deadline.
  r.hal.now_us = 101999;
  r.hal.isr_tick();
  CHECK_EQ(r.hal.channel[0], 800);
  r.hal.now_us = 102000;
  r.hal.isr_tick();
  CHECK_EQ(r.hal.channel[0], 0);
  CHECK_EQ(r.hal.channel[1], 0);
  // A command that arrives before the loop polls again is refused: the fault latches.
  take_replies(r.hal);
  send(r.core, duties(500, 0), 2);
  CHECK_EQ(r.hal.channel[0], 0);
  CHECK_EQ(r.core.faults(), proto::fault_flags::kCommTimeout);
  proto::Nak nak;
  CHECK(last_of(take_replies(r.hal), nak));
  CHECK_EQ(nak.code, proto::nak_code::kInFault);
  CHECK(!r.hal.cutoff_armed);
}

TEST(cutoff_disarmed_by_faults_and_clear_fault) {
  Rig r;
  send(r.core, duties(800, 0), 1);
  send(r.core, proto::EmergencyStop{}, 2);
  CHECK(!r.hal.cutoff_armed);
  send(r.core, proto::ClearFault{}, 3);
  CHECK(!r.hal.cutoff_armed);
  send(r.core, duties(10, 0), 4);
  CHECK(r.hal.cutoff_armed);
}

TEST(ms_until_due_names_the_next_watchdog_or_telemetry_deadline) {
  Rig r;  // t = 1 ms, telemetry every 20 ms, nothing armed
  CHECK_EQ(r.core.ms_until_due(1), 20u);
  send(r.core, proto::Configure{30, 0, 2000}, 1);
  CHECK_EQ(r.core.ms_until_due(1), 0xFFFFFFFFu);  // no telemetry period, not armed: nothing due
  send(r.core, duties(100, 0), 2);  // armed at 1 ms: trips at 1 + 30 + 1
  CHECK_EQ(r.core.ms_until_due(11), 21u);
  r.advance_ms(30);  // t = 31 ms: still on
  CHECK_EQ(r.core.applied(0), 100);
  CHECK_EQ(r.core.ms_until_due(31), 1u);
  r.advance_ms(1);
  CHECK_EQ(r.core.applied(0), 0);
  CHECK_EQ(r.core.ms_until_due(32), 0xFFFFFFFFu);
}

TEST(emergency_stop_latches_and_acks) {
  Rig r;
  send(r.core, duties(1999, 1999, 1999, 1999, 1999), 1);
  send(r.core, proto::EmergencyStop{}, 2);
  for (uint8_t ch = 0; ch < kChannels; ++ch) CHECK_EQ(r.hal.channel[ch], 0);
  CHECK(r.core.faults() & proto::fault_flags::kEmergencyStop);
  proto::Ack ack;
  CHECK(last_of(take_replies(r.hal), ack));
  CHECK_EQ(ack.acked_id, proto::EmergencyStop::kId);
  CHECK_EQ(ack.acked_seq, 2);
  CHECK(r.core.healthy());  // a latched fault with coils off is a healthy state
}

TEST(unknown_message_and_bad_length_get_a_nak) {
  Rig r;
  uint8_t buf[proto::kMaxFrameBytes];
  const uint8_t junk[] = {1, 2, 3};
  uint8_t n = encode_frame(0x7E, 8, junk, sizeof junk, buf, sizeof buf);
  for (uint8_t i = 0; i < n; ++i) r.core.feed_byte(buf[i]);
  proto::Nak nak;
  CHECK(last_of(take_replies(r.hal), nak));
  CHECK_EQ(nak.code, proto::nak_code::kUnknownMessage);
  CHECK_EQ(nak.refers_id, 0x7E);
  CHECK_EQ(nak.refers_seq, 8);
  n = encode_frame(proto::Telemetry::kId, 9, junk, sizeof junk, buf, sizeof buf);  // board->host id
  for (uint8_t i = 0; i < n; ++i) r.core.feed_byte(buf[i]);
  CHECK(last_of(take_replies(r.hal), nak));
  CHECK_EQ(nak.code, proto::nak_code::kUnknownMessage);
  n = encode_frame(proto::SetDuties::kId, 10, junk, sizeof junk, buf, sizeof buf);  // 3 bytes, not 10
  for (uint8_t i = 0; i < n; ++i) r.core.feed_byte(buf[i]);
  CHECK(last_of(take_replies(r.hal), nak));
  CHECK_EQ(nak.code, proto::nak_code::kBadLength);
  CHECK_EQ(r.core.applied(0), 0);
  CHECK_EQ(r.core.telemetry().unknown_messages, 3);
}

TEST(periodic_telemetry_follows_the_configured_period) {
  Rig r;
  take_replies(r.hal);
  r.advance_ms(100);
  int n = 0;
  for (const Reply& rep : take_replies(r.hal)) n += rep.id == proto::Telemetry::kId;
  CHECK(n >= 4 && n <= 6);  // default 20 ms
  send(r.core, proto::Configure{100, 0, 1999}, 1);
  take_replies(r.hal);
  r.advance_ms(100);
  CHECK(take_replies(r.hal).empty());  // period 0: only on request
  send(r.core, proto::RequestTelemetry{}, 2);
  proto::Telemetry t;
  CHECK(last_of(take_replies(r.hal), t));
  CHECK(t.uptime_ms >= 200);
}

TEST(tx_without_room_is_dropped_and_counted_never_blocks) {
  Rig r;
  r.hal.tx_capacity = 10;  // smaller than one duties_ack frame
  send(r.core, duties(10, 10), 1);
  CHECK_EQ(r.core.applied(0), 10);  // the command still took effect
  CHECK(r.hal.tx.empty());
  CHECK(r.core.telemetry().tx_dropped >= 1);
}

TEST(loop_overrun_while_driving_trips) {
  Rig r;
  send(r.core, duties(500, 0), 1);
  r.core.note_loop_time_us(150000);
  CHECK_EQ(r.core.applied(0), 0);
  CHECK(r.core.faults() & proto::fault_flags::kLoopOverrun);
  CHECK_EQ(r.core.telemetry().worst_loop_us, 150000);
}

TEST(rx_overruns_are_counted) {
  Rig r;
  r.core.note_rx_overrun();
  r.core.note_rx_overrun();
  CHECK_EQ(r.core.telemetry().overruns, 2);
}

// clear_fault while driving (no fault latched): coils off, the HAL's cut-off disarmed, so it
// cannot fire later and latch a comm_timeout into the next session.
TEST(clear_fault_while_driving_turns_coils_off_and_disarms_the_cutoff) {
  Rig r;
  send(r.core, duties(800, -300), 1);
  CHECK(r.hal.cutoff_armed);
  send(r.core, proto::ClearFault{}, 2);
  CHECK(!r.hal.cutoff_armed);
  CHECK_EQ(r.core.applied(0), 0);
  CHECK_EQ(r.hal.channel[1], 0);
  r.hal.now_us += 1000000;  // long past the old deadline
  r.hal.isr_tick();
  r.core.poll();
  CHECK_EQ(r.core.faults(), 0);
  send(r.core, duties(10, 0), 3);
  CHECK_EQ(r.core.applied(0), 10);
}

// The board drains its 256-byte receive ring through feed_ring: at most one frame per call,
// the ring index wrapping, garbage and a frame split over calls handled as byte-wise feeding.
TEST(feed_ring_handles_frames_like_feed_byte) {
  uint8_t ring[256] = {};
  uint8_t head = 250;  // the frames wrap around the ring's end
  std::vector<uint8_t> stream = {0x13, 0x37, 0x00};  // garbage, then two commands
  for (uint8_t seq = 1; seq <= 2; ++seq) {
    const std::vector<uint8_t> f = frame_of(duties((int16_t)(100 * seq), -5), seq);
    stream.insert(stream.end(), f.begin(), f.end());
  }
  for (uint8_t b : stream) ring[head++] = b;
  Rig byte_wise, ring_wise;
  feed(byte_wise.core, stream);
  uint8_t tail = 250;
  const uint8_t split = (uint8_t)(tail + 8);  // the first command arrives in two parts
  CHECK(ring_wise.core.feed_ring(ring, tail, (uint8_t)(tail + 3), 64));  // the garbage frame ends
  CHECK(!ring_wise.core.feed_ring(ring, tail, split, 64));                // no 0x00 yet
  CHECK_EQ(tail, split);
  CHECK(ring_wise.core.feed_ring(ring, tail, head, 64));  // the first command, and only it
  CHECK_EQ(ring_wise.core.applied(0), 100);
  CHECK(ring_wise.core.feed_ring(ring, tail, head, 64));
  CHECK_EQ(tail, head);
  CHECK(!ring_wise.core.feed_ring(ring, tail, head, 64));  // nothing left
  CHECK_EQ(ring_wise.core.applied(0), byte_wise.core.applied(0));
  CHECK_EQ(ring_wise.core.applied(1), -5);
  CHECK_EQ(ring_wise.core.frame_counters().good_frames, byte_wise.core.frame_counters().good_frames);
  CHECK_EQ(ring_wise.core.frame_counters().framing_errors, byte_wise.core.frame_counters().framing_errors);
  CHECK(take_replies(ring_wise.hal).size() == take_replies(byte_wise.hal).size());
}

TEST(feed_ring_stops_at_its_budget) {
  uint8_t ring[256] = {};
  const std::vector<uint8_t> f = frame_of(duties(700, 0), 1);
  uint8_t head = 0;
  for (uint8_t b : f) ring[head++] = b;
  Rig r;
  uint8_t tail = 0;
  CHECK(!r.core.feed_ring(ring, tail, head, 5));
  CHECK_EQ(tail, 5);
  CHECK(r.core.feed_ring(ring, tail, head, 64));
  CHECK_EQ(r.core.applied(0), 700);
}

int main(int argc, char** argv) { return check::run_all(argc, argv); }
