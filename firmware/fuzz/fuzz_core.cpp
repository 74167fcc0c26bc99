// libFuzzer harness: arbitrary bytes into the frame decoder and the core's dispatch.
// Checks, on every input: no crash or out-of-bounds access (ASan/UBSan), no applied duty beyond
// the duty limit, coils off whenever a fault is latched, every accepted frame's CRC valid (the
// decoder re-encodes it bit-exactly), and resync: a valid frame after the garbage is accepted.
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>

#include "../core/core.h"
#include "../core/frame.h"
#include "../tests/fake_hal.h"

using namespace pentabot;

namespace {
void require(bool ok) {
  if (!ok) abort();
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  // 1. the bare decoder: whatever it accepts must be a frame it could have encoded itself.
  FrameDecoder dec;
  for (size_t i = 0; i < size; ++i) {
    if (dec.feed(data[i])) {
      // Recompute the CRC independently over [id][seq][payload]; it must equal the trailer.
      uint8_t raw[proto::kMaxRawBytes];
      const uint8_t len = dec.payload_len();
      require(len + proto::kHeaderBytes + proto::kCrcBytes <= proto::kMaxRawBytes);
      raw[0] = dec.id();
      raw[1] = dec.seq();
      for (uint8_t k = 0; k < len; ++k) raw[2 + k] = dec.payload()[k];
      const uint16_t crc = crc16(raw, (uint8_t)(len + 2));
      require(dec.payload()[len] == (uint8_t)crc && dec.payload()[len + 1] == (uint8_t)(crc >> 8));
    }
  }
  // Resync: one delimiter then a valid frame must always get through.
  dec.feed(0);
  uint8_t good[proto::kMaxFrameBytes];
  proto::SetDuties sd{{1, -2, 3, -4, 5}};
  const uint8_t gn = encode_message(sd, 0x5A, good, sizeof good);
  int accepted = 0;
  for (uint8_t i = 0; i < gn; ++i) accepted += dec.feed(good[i]);
  require(accepted == 1 && dec.id() == proto::SetDuties::kId && dec.seq() == 0x5A);

  // 2. the core: bytes as commands, with the clock advancing and the loop polling.
  FakeHal hal;
  hal.tx_capacity = 128;
  Core core(hal);
  core.begin(0);
  for (size_t i = 0; i < size; ++i) {
    core.feed_byte(data[i]);
    if ((i & 7) == 7) {
      hal.now_us += 997u * data[i];  // up to ~250 ms per step: exercises the watchdog
      hal.isr_tick();                 // the board's timer interrupt may cut off first
      core.poll();
      hal.tx.clear();
    }
    for (uint8_t ch = 0; ch < kChannels; ++ch) {
      const int16_t d = core.applied(ch);
      require(d <= (int16_t)core.duty_limit() && d >= -(int16_t)core.duty_limit());
      require(core.faults() == 0 || d == 0);
      require(hal.channel[ch] == d);
    }
    require(core.healthy());
  }
  return 0;
}
