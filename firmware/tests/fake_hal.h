// A scriptable HAL for native tests, fuzzing and benches: a settable clock and a bounded TX buffer.
#pragma once
#include <stdint.h>

#include <vector>

#include "../core/frame.h"
#include "../core/hal.h"

namespace pentabot {

struct FakeHal : Hal {
  uint64_t now_us = 0;
  uint16_t tx_capacity = 256;  // bytes the host has not read yet may not exceed this
  std::vector<uint8_t> tx;     // bytes written and not yet taken by the test
  int16_t channel[kChannels] = {0, 0, 0, 0, 0};  // signed counts last written per channel
  uint32_t set_calls = 0;

  void set_channel(uint8_t ch, uint16_t counts, bool reverse) override {
    if (ch < kChannels) channel[ch] = (int16_t)(reverse ? -(int)counts : (int)counts);
    ++set_calls;
  }
  uint32_t millis() override { return (uint32_t)(now_us / 1000); }
  // The cut-off as the board's timer interrupt runs it: call isr_tick() to let it look.
  bool cutoff_armed = false, cutoff_fired = false;
  uint32_t cutoff_deadline_ms = 0;
  bool arm_cutoff(uint32_t deadline_ms) override {
    if (cutoff_fired) return false;
    cutoff_deadline_ms = deadline_ms;
    cutoff_armed = true;
    return true;
  }
  void disarm_cutoff() override { cutoff_armed = false; }
  bool take_cutoff_fired() override {
    const bool f = cutoff_fired;
    cutoff_fired = false;
    return f;
  }
  void isr_tick() {
    if (cutoff_armed && (int32_t)(millis() - cutoff_deadline_ms) >= 0) {
      for (auto& c : channel) c = 0;
      cutoff_armed = false;
      cutoff_fired = true;
    }
  }
  uint8_t tx_write(const uint8_t* data, uint8_t len) override {
    uint8_t n = 0;
    while (n < len && tx.size() < tx_capacity) tx.push_back(data[n++]);
    return n;
  }
  uint8_t tx_free() override {
    const size_t room = tx.size() >= tx_capacity ? 0 : tx_capacity - tx.size();
    return room > 255 ? 255 : (uint8_t)room;
  }
};

// One decoded frame the core sent.
struct Reply {
  uint8_t id, seq, len;
  uint8_t payload[proto::kMaxRawBytes];
};

// Decode (and consume) everything the core transmitted.
inline std::vector<Reply> take_replies(FakeHal& hal) {
  std::vector<Reply> out;
  FrameDecoder dec;
  for (uint8_t b : hal.tx) {
    if (dec.feed(b)) {
      Reply r{dec.id(), dec.seq(), dec.payload_len(), {}};
      for (uint8_t i = 0; i < r.len; ++i) r.payload[i] = dec.payload()[i];
      out.push_back(r);
    }
  }
  hal.tx.clear();
  return out;
}

}  // namespace pentabot
