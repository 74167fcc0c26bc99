// Frame codec of the protocol: CRC-16/CCITT-FALSE, COBS encoder, byte-at-a-time decoder with resync.
#pragma once
#include <stdint.h>

#include "protocol_gen.h"

#if defined(__AVR__)
#include <avr/pgmspace.h>
#define PENTABOT_FLASH PROGMEM
#else
#define PENTABOT_FLASH
#endif

namespace pentabot {

// CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no xorout), table-driven: one
// lookup per byte. The 256 entries are split into a high-byte and a low-byte table, each
// 256-aligned, so on the AVR an entry is two `lpm` from (table page, index) (~11 cycles a
// byte with the XORs, where one word table costs ~16); the tables live in flash.
struct CrcHalfTable {
  uint8_t v[256];
};
constexpr uint16_t crc_table_entry(unsigned byte) {
  uint16_t crc = (uint16_t)(byte << 8);
  for (int bit = 0; bit < 8; ++bit) crc = (uint16_t)((crc & 0x8000) ? (crc << 1) ^ proto::kCrcPoly : crc << 1);
  return crc;
}
constexpr CrcHalfTable make_crc_half(bool high) {
  CrcHalfTable t{};
  for (unsigned byte = 0; byte < 256; ++byte) {
    const uint16_t e = crc_table_entry(byte);
    t.v[byte] = (uint8_t)(high ? e >> 8 : e);
  }
  return t;
}
extern const CrcHalfTable kCrcHigh PENTABOT_FLASH __attribute__((aligned(256)));
extern const CrcHalfTable kCrcLow PENTABOT_FLASH __attribute__((aligned(256)));

// One byte; always inlined: -Os would otherwise pay a call per byte, more than the lookup.
// crc' = (crc << 8) ^ T[(crc >> 8) ^ b]: the new high byte is the old low byte ^ T.hi, the
// new low byte T.lo.
__attribute__((always_inline)) inline uint16_t crc16_update(uint16_t crc, uint8_t b) {
#if defined(__AVR__)
  // Z = (page of the table, i): no 16-bit address arithmetic; 11 cycles. Both tables are
  // below 64 KiB (progmem comes first in .text), where plain lpm reaches.
  __asm__("eor %B[crc], %[b]\n\t"    // i = crc.hi ^ b
          "mov r30, %B[crc]\n\t"
          "ldi r31, hi8(%[th])\n\t"
          "lpm %B[crc], Z\n\t"       // crc.hi = T.hi[i] ^ crc.lo
          "eor %B[crc], %A[crc]\n\t"
          "ldi r31, hi8(%[tl])\n\t"
          "lpm %A[crc], Z"            // crc.lo = T.lo[i]
          : [crc] "+r"(crc)
          : [b] "r"(b), [th] "i"(&kCrcHigh), [tl] "i"(&kCrcLow)
          : "r30", "r31");
  return crc;
#else
  const uint8_t i = (uint8_t)((crc >> 8) ^ b);
  return (uint16_t)((crc << 8) ^ ((uint16_t)kCrcHigh.v[i] << 8 | kCrcLow.v[i]));
#endif
}

// The same CRC over a buffer.
uint16_t crc16(const uint8_t* data, uint8_t len, uint16_t crc = proto::kCrcInit);

// Encoded size of a frame with a `len`-byte payload (COBS adds one code byte below 254 raw
// bytes, plus the 0x00 delimiter).
constexpr uint8_t frame_bytes(uint8_t len) { return (uint8_t)(len + proto::kHeaderBytes + proto::kCrcBytes + 2); }

// COBS in one pass (frames are shorter than 254 bytes, so no block ever needs splitting):
// out[code] waits for the distance to the next zero, written when that zero or the end
// comes. Out is anything indexable by uint8_t: an array, or a ring whose index wraps; the
// frame starts at out[first] (a ring's head: the indices are the ring's own, so a ring slot
// costs no addition per byte).
template <class Out>
struct CobsWriter {
  Out& out;
  uint8_t code, w;
  CobsWriter(Out& o, uint8_t first) : out(o), code(first), w((uint8_t)(first + 1)) {}
  __attribute__((always_inline)) void put(uint8_t b) {
    if (b == 0) {
      out[code] = (uint8_t)(w - code);
      code = w;
    } else {
      out[w] = b;
    }
    w = (uint8_t)(w + 1);
  }
  __attribute__((always_inline)) void finish() {
    out[code] = (uint8_t)(w - code);
    out[w] = 0;
  }
};

// Encode [id][seq][payload][crc16 LE] as COBS + 0x00 into out[first .. first +
// frame_bytes(len)), CRC and COBS in one pass; returns frame_bytes(len). The caller checks
// the room and the protocol's frame limit.
template <class Out>
uint8_t encode_frame_into(Out& out, uint8_t id, uint8_t seq, const uint8_t* payload, uint8_t len, uint8_t first = 0) {
  CobsWriter<Out> cobs(out, first);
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
  cobs.finish();
  return frame_bytes(len);
}

// The same into a buffer. Returns the bytes written, or 0 if the frame does not fit out_cap
// or the protocol's frame limit.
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

// Byte-at-a-time decoder: each byte is COBS-decoded and added to the CRC as it arrives (the
// inline fast path is a few dozen cycles on the AVR, so a 1 Mbaud stream, a byte every 160
// cycles, is kept up with); the 0x00 that completes a frame checks length and CRC. An
// over-long frame is dropped up to the next 0x00. No heap; memory is one decoded frame.
class FrameDecoder {
 public:
  // Feed one byte. Returns true when a frame with a valid CRC completed; then id(), seq(),
  // payload() and payload_len() describe it until the next feed().
  __attribute__((always_inline)) bool feed(uint8_t b) {
    const OneByte one{b};
    uint8_t tail = 0, budget = 1;
    return feed_run(one, tail, 1, budget) == kFrameValid;
  }

  // Feed ring[tail], ring[tail + 1] ... (a uint8_t index that wraps, as in a 256-byte ring)
  // up to `head`, at most `budget` bytes, stopping after the first 0x00; tail and budget
  // advance past what was fed. Returns kFrameValid when that 0x00 completed a frame with a
  // valid CRC (then id() ... describe it), kFrameDropped when it ended a bad one, else
  // kNoFrameEnd. The decoder's state lives in registers for the run: the board drains its
  // whole receive ring through this (~15 cycles a byte on the AVR).
  template <class Ring>
  __attribute__((always_inline)) uint8_t feed_run(const Ring& ring, uint8_t& tail, uint8_t head, uint8_t& budget) {
    uint8_t len = len_, left = block_left_, code = code_;
    uint16_t crc = crc_;
    uint8_t* out = buf_ + w_;
    bool overlong = overlong_, ended = false;
    const uint8_t start = tail;
    uint8_t n = (uint8_t)(head - tail);
    if (n > budget) n = budget;
    const uint8_t stop = (uint8_t)(tail + n);
    while (tail != stop) {
      uint8_t b = ring[tail];
      tail = (uint8_t)(tail + 1);
      if (b == 0) {
        ended = true;
        break;
      }
      // No room for this byte: drop up to the next 0x00. len stops growing then, so this also
      // skips every later byte of an over-long frame (one test per byte, not two).
      if (len >= proto::kMaxFrameBytes - 1) {
        overlong = true;
        continue;
      }
      ++len;
      if (__builtin_expect(left == 0, 0)) {  // a code byte: it ends the previous block, which stood for a zero
        const bool zero = code != 0 && code != 0xFF;
        code = b;
        left = (uint8_t)(b - 1);
        if (!zero) continue;
        b = 0;
      } else {
        --left;
      }
      // Decoded bytes trail the encoded ones by at least the first code byte, so with
      // len <= kMaxFrameBytes - 1 here out < buf_ + kMaxRawBytes.
      *out++ = b;
      crc = crc16_update(crc, b);  // over every decoded byte, its own CRC included (finish())
    }
    budget = (uint8_t)(budget - (uint8_t)(tail - start));
    const uint8_t w = (uint8_t)(out - buf_);
    len_ = len;
    w_ = w;
    block_left_ = left;
    code_ = code;
    crc_ = crc;
    overlong_ = overlong;
    if (!ended) return kNoFrameEnd;
    return end_of_frame() ? kFrameValid : kFrameDropped;
  }
  static constexpr uint8_t kNoFrameEnd = 0, kFrameDropped = 1, kFrameValid = 2;
  void reset();  // drop a partial frame

  uint8_t id() const { return buf_[0]; }
  uint8_t seq() const { return buf_[1]; }
  const uint8_t* payload() const { return buf_ + proto::kHeaderBytes; }
  uint8_t payload_len() const { return payload_len_; }
  const FrameCounters& counters() const { return counters_; }

 private:
  struct OneByte {
    uint8_t b;
    uint8_t operator[](uint8_t) const { return b; }
  };
  bool end_of_frame();
  bool finish();
  void restart();
  uint8_t buf_[proto::kMaxRawBytes];  // decoded bytes of the frame so far
  uint8_t len_ = 0;        // encoded bytes of the frame so far
  uint8_t w_ = 0;          // decoded bytes in buf_
  uint8_t block_left_ = 0; // data bytes still due in the current COBS block; 0: a code byte is next
  uint8_t code_ = 0;       // code byte of the current block (0: none yet in this frame)
  uint8_t payload_len_ = 0;
  uint16_t crc_ = proto::kCrcInit;  // CRC of the decoded bytes so far
  bool overlong_ = false;
  FrameCounters counters_;
};

}  // namespace pentabot
