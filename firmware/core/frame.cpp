// Frame codec implementation: CRC, COBS encoding and the resynchronizing byte-wise decoder.
#include "frame.h"

namespace pentabot {

const CrcHalfTable kCrcHigh PENTABOT_FLASH __attribute__((aligned(256))) = make_crc_half(true);
const CrcHalfTable kCrcLow PENTABOT_FLASH __attribute__((aligned(256))) = make_crc_half(false);

uint16_t crc16(const uint8_t* data, uint8_t len, uint16_t crc) {
  for (uint8_t i = 0; i < len; ++i) crc = crc16_update(crc, data[i]);
  return crc;
}

uint8_t encode_frame(uint8_t id, uint8_t seq, const uint8_t* payload, uint8_t len, uint8_t* out, uint8_t out_cap) {
  // Raw <= 62 bytes -> COBS adds exactly one code byte, plus the delimiter.
  if ((uint16_t)len + proto::kHeaderBytes + proto::kCrcBytes > proto::kMaxRawBytes || frame_bytes(len) > out_cap) return 0;
  return encode_frame_into(out, id, seq, payload, len);
}

void FrameDecoder::restart() {
  len_ = 0;
  w_ = 0;
  crc_ = proto::kCrcInit;
  block_left_ = 0;
  code_ = 0;
  overlong_ = false;
}

void FrameDecoder::reset() { restart(); }

bool FrameDecoder::end_of_frame() {
  bool ok = false;
  if (overlong_) {
    ++counters_.framing_errors;
  } else if (len_ > 0) {
    ok = finish();
  }
  restart();
  return ok;
}

// The 0x00 arrived: check that the last block was complete, the length and the CRC.
bool FrameDecoder::finish() {
  if (block_left_ != 0) {
    ++counters_.framing_errors;
    return false;
  }
  if (w_ < proto::kHeaderBytes + proto::kCrcBytes || w_ > proto::kMaxRawBytes) {
    ++counters_.framing_errors;
    return false;
  }
  const uint8_t body = (uint8_t)(w_ - proto::kCrcBytes);
  const uint8_t lo = buf_[body], hi = buf_[body + 1];
  // crc_ ran over the body and then its two CRC bytes (feed_run, no second pass over the
  // frame). Feeding fixed bytes is a bijection of the 16-bit register (linear, times x^8 mod
  // the polynomial per byte), so crc16(body) == got exactly when feeding lo, hi to got
  // lands where feeding them to crc16(body) did.
  const uint16_t got = (uint16_t)(lo | ((uint16_t)hi << 8));
  if (crc16_update(crc16_update(got, lo), hi) != crc_) {
    ++counters_.crc_errors;
    return false;
  }
  ++counters_.good_frames;
  payload_len_ = (uint8_t)(body - proto::kHeaderBytes);
  return true;
}

}  // namespace pentabot
