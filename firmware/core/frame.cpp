// Frame codec implementation: CRC, COBS encoding and the resynchronizing byte-wise decoder.
#include "frame.h"

namespace pentabot {

const CrcTable kCrcTable PENTABOT_FLASH = make_crc_table();

uint16_t crc16(const uint8_t* data, uint8_t len, uint16_t crc) {
  for (uint8_t i = 0; i < len; ++i) crc = crc16_update(crc, data[i]);
  return crc;
}

namespace {

// COBS in one pass (frames are shorter than 254 bytes, so no block ever needs splitting):
// out[code] waits for the distance to the next zero, written when that zero or the end comes.
struct CobsWriter {
  uint8_t* out;
  uint8_t code = 0, w = 1;
  __attribute__((always_inline)) void put(uint8_t b) {
    if (b == 0) {
      out[code] = (uint8_t)(w - code);
      code = w++;
    } else {
      out[w++] = b;
    }
  }
  uint8_t finish() {
    out[code] = (uint8_t)(w - code);
    out[w++] = 0;
    return w;
  }
};

}  // namespace

uint8_t encode_frame(uint8_t id, uint8_t seq, const uint8_t* payload, uint8_t len, uint8_t* out, uint8_t out_cap) {
  const uint16_t raw_len = (uint16_t)len + proto::kHeaderBytes + proto::kCrcBytes;
  // Raw <= 62 bytes -> COBS adds exactly one code byte, plus the delimiter.
  if (raw_len > proto::kMaxRawBytes || raw_len + 2 > out_cap) return 0;
  CobsWriter cobs{out};
  uint16_t crc = crc16_update(proto::kCrcInit, id);
  cobs.put(id);
  crc = crc16_update(crc, seq);
  cobs.put(seq);
  for (uint8_t i = 0; i < len; ++i) {
    const uint8_t b = payload[i];
    crc = crc16_update(crc, b);
    cobs.put(b);
  }
  cobs.put((uint8_t)crc);
  cobs.put((uint8_t)(crc >> 8));
  return cobs.finish();
}

void FrameDecoder::restart() {
  len_ = 0;
  w_ = 0;
  block_left_ = 0;
  code_ = 0;
  crc_ = proto::kCrcInit;
  overlong_ = false;
}

void FrameDecoder::reset() { restart(); }

bool FrameDecoder::feed(uint8_t b) {
  if (b == 0) {
    bool ok = false;
    if (overlong_) {
      ++counters_.framing_errors;
    } else if (len_ > 0) {
      ok = finish();
    }
    restart();
    return ok;
  }
  if (overlong_) return false;
  if (len_ >= proto::kMaxFrameBytes - 1) {  // no room for this byte: drop up to the next 0x00
    overlong_ = true;
    return false;
  }
  ++len_;
  uint8_t out = b;
  if (block_left_ == 0) {  // a code byte: it ends the previous block, which stood for a zero
    const bool zero = code_ != 0 && code_ != 0xFF;
    code_ = b;
    block_left_ = (uint8_t)(b - 1);
    if (!zero) return false;
    out = 0;
  } else {
    --block_left_;
  }
  // Decoded bytes trail the encoded ones by at least the first code byte, so with
  // len_ <= kMaxFrameBytes - 1 here w_ < kMaxRawBytes. The CRC runs two bytes behind: the
  // last two decoded bytes are the frame's CRC.
  if (w_ >= 2) crc_ = crc16_update(crc_, buf_[w_ - 2]);
  buf_[w_++] = out;
  return false;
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
  const uint16_t got = (uint16_t)(buf_[body] | ((uint16_t)buf_[body + 1] << 8));
  if (crc_ != got) {
    ++counters_.crc_errors;
    return false;
  }
  ++counters_.good_frames;
  payload_len_ = (uint8_t)(body - proto::kHeaderBytes);
  return true;
}

}  // namespace pentabot
