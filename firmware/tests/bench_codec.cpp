// Native codec benchmark: ns per frame to encode and decode set_duties, duties_ack and telemetry (median of repeats).
// Prints one JSON object on stdout; `pentabot bench codec` runs it beside the Python codec.
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include <algorithm>
#include <vector>

#include "../core/frame.h"

using namespace pentabot;

namespace {
volatile uint32_t g_sink;

double now_ns() {
  timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec * 1e9 + ts.tv_nsec;
}

template <class M>
void bench(const char* name, M m, int iters, int repeats, bool last) {
  uint8_t frame[proto::kMaxFrameBytes];
  std::vector<double> enc, dec;
  uint8_t n = 0;
  for (int r = 0; r < repeats; ++r) {
    double t0 = now_ns();
    for (int i = 0; i < iters; ++i) {
      n = encode_message(m, (uint8_t)i, frame, sizeof frame);
      g_sink += frame[n / 2];
    }
    enc.push_back((now_ns() - t0) / iters);
    FrameDecoder d;
    t0 = now_ns();
    for (int i = 0; i < iters; ++i) {
      for (uint8_t k = 0; k < n; ++k) {
        if (d.feed(frame[k])) {
          M out;
          proto::decode_payload(d.payload(), d.payload_len(), out);
          g_sink += d.seq();
        }
      }
    }
    dec.push_back((now_ns() - t0) / iters);
    if (d.counters().good_frames != (uint32_t)iters) abort();
  }
  std::sort(enc.begin(), enc.end());
  std::sort(dec.begin(), dec.end());
  printf("  \"%s\": {\"frame_bytes\": %u, \"encode_ns\": %.1f, \"decode_ns\": %.1f}%s\n", name, n, enc[enc.size() / 2],
         dec[dec.size() / 2], last ? "" : ",");
}
}  // namespace

int main(int argc, char** argv) {
  const int iters = argc > 1 ? atoi(argv[1]) : 200000;
  const int repeats = argc > 2 ? atoi(argv[2]) : 7;
  proto::SetDuties sd{{2000, -2000, 0, 1, -1}};
  proto::Telemetry t{};
  for (int ch = 0; ch < 5; ++ch) t.applied[ch] = (int16_t)(ch * 300 - 600);
  t.good_frames = 123456;
  t.uptime_ms = 987654;
  proto::DutiesAck a{};
  a.acked_seq = 7;
  for (int ch = 0; ch < 5; ++ch) a.applied[ch] = (int16_t)(ch * 400 - 800);
  printf("{\n");
  bench("set_duties", sd, iters, repeats, false);
  bench("duties_ack", a, iters, repeats, false);
  bench("telemetry", t, iters, repeats, true);
  printf("}\n");
  return 0;
}
