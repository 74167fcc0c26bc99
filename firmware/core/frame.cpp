// Frame codec implementation: CRC, COBS encoding and the resynchronizing byte-wise decoder.
#include "frame.h"

namespace pentabot {

uint16_t crc16(const uint8_t* data, uint8_t len, uint16_t crc) {
  // Byte-wise shift/xor form of poly 0x1021 (no table: the AVR has 8 KiB of RAM; ~8x faster
  // than bit by bit). test_core checks it against the named algorithm's check value.
  static_assert(proto::kCrcPoly == 0x1021, "the shift/xor form below is specific to poly 0x1021");
  for (uint8_t i = 0; i < len; ++i) {
    uint16_t x = (uint16_t)((crc >> 8) | (crc << 8));
    x ^= data[i];
    x ^= (uint8_t)(x & 0xFF) >> 4;
    x ^= (uint16_t)(x << 12);
    x ^= (uint16_t)((x & 0xFF) << 5);
    crc = x;
  }
  return crc;
}

uint8_t encode_frame(uint8_t id, uint8_t seq, const uint8_t* payload, uint8_t len, uint8_t* out, uint8_t out_cap) {
  const uint16_t raw_len = (uint16_t)len + proto::kHeaderBytes + proto::kCrcBytes;
  // Raw <= 62 bytes -> COBS adds exactly one code byte, plus the delimiter.
  if (raw_len > proto::kMaxRawBytes || raw_len + 2 > out_cap) return 0;
  uint8_t raw[proto::kMaxRawBytes];
  raw[0] = id;
  raw[1] = seq;
  for (uint8_t i = 0; i < len; ++i) raw[proto::kHeaderBytes + i] = payload[i];
  const uint16_t crc = crc16(raw, (uint8_t)(len + proto::kHeaderBytes));
  raw[raw_len - 2] = (uint8_t)crc;
  raw[raw_len - 1] = (uint8_t)(crc >> 8);

  uint8_t code_pos = 0, w = 1, code = 1;
  for (uint8_t i = 0; i < raw_len; ++i) {
    if (raw[i] == 0) {
      out[code_pos] = code;
      code_pos = w++;
      code = 1;
    } else {
      out[w++] = raw[i];
      ++code;
    }
  }
  out[code_pos] = code;
  out[w++] = 0;
  return w;
}

void FrameDecoder::reset() {
  len_ = 0;
  overlong_ = false;
}

bool FrameDecoder::feed(uint8_t b) {
  if (b != 0) {
    if (overlong_) return false;
    if (len_ >= proto::kMaxFrameBytes - 1) {  // no room for this byte: drop up to the next 0x00
      overlong_ = true;
      return false;
    }
    buf_[len_++] = b;
    return false;
  }
  bool ok = false;
  if (overlong_) {
    ++counters_.framing_errors;
  } else if (len_ > 0) {
    ok = finish();
  }
  len_ = 0;
  overlong_ = false;
  return ok;
}

// COBS-decode buf_[0..len_) in place (output never outruns input), then check length and CRC.
bool FrameDecoder::finish() {
  uint8_t r = 0, w = 0;
  while (r < len_) {
    const uint8_t code = buf_[r++];
    if ((uint16_t)r + code - 1 > len_) {
      ++counters_.framing_errors;
      return false;
    }
    for (uint8_t k = 1; k < code; ++k) buf_[w++] = buf_[r++];
    if (code != 0xFF && r < len_) buf_[w++] = 0;
  }
  if (w < proto::kHeaderBytes + proto::kCrcBytes || w > proto::kMaxRawBytes) {
    ++counters_.framing_errors;
    return false;
  }
  const uint8_t body = (uint8_t)(w - proto::kCrcBytes);
  const uint16_t got = (uint16_t)(buf_[body] | ((uint16_t)buf_[body + 1] << 8));
  if (crc16(buf_, body) != got) {
    ++counters_.crc_errors;
    return false;
  }
  ++counters_.good_frames;
  payload_len_ = (uint8_t)(body - proto::kHeaderBytes);
  return true;
}

}  // namespace pentabot
