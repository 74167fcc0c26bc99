// Differential-test helper: decode byte streams with the C++ FrameDecoder and print what it accepted.
// stdin: one hex-encoded stream per line. stdout, per line: "good crc framing|id:seq:payloadhex ..."
// tests/test_fuzz_differential.py feeds the same streams to the Python decoder and compares.
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include <string>

#include "../core/frame.h"

using namespace pentabot;

namespace {
int hexval(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}
}  // namespace

int main() {
  static char line[1 << 20];
  while (fgets(line, sizeof line, stdin)) {
    FrameDecoder dec;
    std::string frames;
    const size_t n = strcspn(line, "\r\n");
    for (size_t i = 0; i + 1 < n; i += 2) {
      const int hi = hexval(line[i]), lo = hexval(line[i + 1]);
      if (hi < 0 || lo < 0) return 2;
      if (dec.feed((uint8_t)(hi * 16 + lo))) {
        char buf[8];
        snprintf(buf, sizeof buf, " %02x:%02x:", dec.id(), dec.seq());
        frames += buf;
        for (uint8_t k = 0; k < dec.payload_len(); ++k) {
          snprintf(buf, sizeof buf, "%02x", dec.payload()[k]);
          frames += buf;
        }
      }
    }
    const FrameCounters& c = dec.counters();
    printf("%u %u %u|%s\n", (unsigned)c.good_frames, (unsigned)c.crc_errors, (unsigned)c.framing_errors, frames.c_str());
  }
  return 0;
}
