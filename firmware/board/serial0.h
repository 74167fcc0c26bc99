// UART0 (the USB serial port of the Mega) with interrupt-driven receive and transmit rings.
#pragma once

#include <avr/io.h>
#include <stdint.h>
#include <util/atomic.h>

#include "frame.h"

#ifndef PENTABOT_BAUD
#define PENTABOT_BAUD 115200UL  // build option: -DPENTABOT_BAUD=1000000UL for 1 Mbaud (serial0.cpp checks it)
#endif

namespace pentabot {
namespace board {

// 8N1 at PENTABOT_BAUD with U2X; enables the receive interrupt.
void serial_begin();

namespace detail {
extern uint8_t g_rx[256];
extern volatile uint8_t g_rx_head;
extern volatile uint8_t g_rx_tail;
extern volatile uint8_t g_rx_frames;  // frame delimiters (0x00) stored by the RX ISR, wraps
extern uint8_t g_rx_frames_taken;     // ... and read by the main loop
extern uint8_t g_tx[256];             // the transmit ring, 256-aligned
extern volatile uint8_t g_tx_head;
extern volatile uint8_t g_tx_tail;
// Orders plain ring-byte accesses against the volatile indices (no instruction).
__attribute__((always_inline)) inline void barrier() { __asm__ __volatile__("" ::: "memory"); }
// The UDRE interrupt on: it sends what the ring holds.
__attribute__((always_inline)) inline void start_transmit() {
  // UCSR0B is beyond sbi's reach (read-modify-write) and the UDRE ISR writes it too.
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { UCSR0B |= _BV(UDRIE0); }
}
}  // namespace detail

// Fill level at which the main loop drains the ring without a complete frame in it (a long
// run of garbage has no 0x00 to end it).
constexpr uint8_t kRxDrainAt = 96;

// Hand the received bytes to sink(ring, tail, head) -> bool, which consumes ring[tail ..
// head) (advancing tail, through at most one frame's 0x00) and says whether a frame ended
// (a frame taken, for serial_rx_ready). The ring slots it consumed are freed afterwards.
// The receive ring as sink sees it: ring[i] for a uint8_t i. 256-aligned, so a slot's address
// is (ring page, index): no 16-bit addition per byte.
struct RxRing {
  __attribute__((always_inline)) uint8_t operator[](uint8_t i) const {
    return *reinterpret_cast<const uint8_t*>((reinterpret_cast<uintptr_t>(detail::g_rx) & 0xFF00u) | i);
  }
};

template <class Sink>
__attribute__((always_inline)) inline void serial_drain(Sink sink) {
  uint8_t tail = detail::g_rx_tail;
  const uint8_t head = detail::g_rx_head;
  detail::barrier();
  if (sink(RxRing(), tail, head)) ++detail::g_rx_frames_taken;
  detail::barrier();
  detail::g_rx_tail = tail;
}

// True when the main loop has receive work: a whole frame (its 0x00 arrived) in the ring, or
// the ring kRxDrainAt full. The loop sleeps otherwise: single bytes wake the CPU for the RX
// interrupt only, and a frame is decoded in one go once it is complete.
__attribute__((always_inline)) inline bool serial_rx_ready() {
  return detail::g_rx_frames != detail::g_rx_frames_taken ||
         static_cast<uint8_t>(detail::g_rx_head - detail::g_rx_tail) >= kRxDrainAt;
}

// Overrun events since the last call (a run of bytes lost to a full receive ring counts once,
// so does a hardware data overrun); resets to 0.
uint8_t serial_take_overruns();

// Queue up to `len` bytes for transmission without blocking; returns how many were queued.
uint8_t serial_write(const uint8_t* data, uint8_t len);

// Free bytes in the transmit ring.
uint8_t serial_tx_free();

// The transmit ring as the frame encoder sees it: ring[i] for a uint8_t i, the ring's own
// index (256-aligned: a slot's address is (ring page, index), no 16-bit addition per byte).
struct TxRing {
  __attribute__((always_inline)) uint8_t& operator[](uint8_t i) const {
    return *reinterpret_cast<uint8_t*>((reinterpret_cast<uintptr_t>(detail::g_tx) & 0xFF00u) | i);
  }
};

// Encode one frame (frame.h) straight into the transmit ring, all or nothing: false, with
// nothing queued, when it does not fit. Inline: each reply's send() gets its own copy, the
// set_duties ack's without a call.
__attribute__((always_inline)) inline bool serial_write_frame(uint8_t id, uint8_t seq, const uint8_t* payload,
                                                              uint8_t len) {
  const uint8_t n = frame_bytes(len);
  const uint8_t head = detail::g_tx_head;
  if (len > proto::kMaxRawBytes - proto::kHeaderBytes - proto::kCrcBytes ||
      static_cast<uint8_t>(detail::g_tx_tail - head - 1) < n) {
    return false;
  }
  TxRing ring;
  encode_frame_into(ring, id, seq, payload, len, head);
  detail::barrier();  // the bytes are in the ring before the head says so
  detail::g_tx_head = static_cast<uint8_t>(head + n);  // publish the whole frame at once
  detail::start_transmit();
  return true;
}

}  // namespace board
}  // namespace pentabot
