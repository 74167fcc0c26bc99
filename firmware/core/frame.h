// Frame codec of the protocol: CRC-16/CCITT-FALSE, COBS encoder, byte-at-a-time decoder with resync.
#pragma once
#include <stdint.h>

#include "protocol_gen.h"

namespace pentabot {

// CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no xorout).
uint16_t crc16(const uint8_t* data, uint8_t len, uint16_t crc = proto::kCrcInit);

// Encode [id][seq][payload][crc16 LE] as COBS + 0x00 into out. Returns the bytes written, or
// 0 if the frame does not fit out_cap or the protocol's frame limit.
uint8_t encode_frame(uint8_t id, uint8_t seq, const uint8_t* payload, uint8_t len, uint8_t* out, uint8_t out_cap);

// Typed helper: encode a generated message struct.
template <class M>
uint8_t encode_message(const M& m, uint8_t seq, uint8_t* out, uint8_t out_cap) {
  uint8_t payload[M::kSize > 0 ? M::kSize : 1] = {};
  proto::encode_payload(m, payload);
  return encode_frame(M::kId, seq, payload, M::kSize, out, out_cap);
}

// Counters of what the decoder dropped; each bad frame lands in exactly one.
struct FrameCounters {
  uint32_t good_frames = 0;     // CRC valid (id not yet checked)
  uint32_t crc_errors = 0;
  uint32_t framing_errors = 0;  // bad COBS, too short, or over-long
};

// Byte-at-a-time decoder: bytes accumulate up to the next 0x00, which completes a frame.
// An over-long frame is dropped up to the next 0x00. No heap; memory is one frame.
class FrameDecoder {
 public:
  // Feed one byte. Returns true when a frame with a valid CRC completed; then id(), seq(),
  // payload() and payload_len() describe it until the next feed().
  bool feed(uint8_t b);
  void reset();  // drop a partial frame

  uint8_t id() const { return buf_[0]; }
  uint8_t seq() const { return buf_[1]; }
  const uint8_t* payload() const { return buf_ + proto::kHeaderBytes; }
  uint8_t payload_len() const { return payload_len_; }
  const FrameCounters& counters() const { return counters_; }

 private:
  bool finish();
  uint8_t buf_[proto::kMaxFrameBytes];  // encoded bytes, decoded in place at the delimiter
  uint8_t len_ = 0;
  uint8_t payload_len_ = 0;
  bool overlong_ = false;
  FrameCounters counters_;
};

}  // namespace pentabot
