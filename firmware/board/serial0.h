// UART0 (the USB serial port of the Mega) with interrupt-driven receive and transmit rings.
#pragma once

#include <stdint.h>

#ifndef PENTABOT_BAUD
#define PENTABOT_BAUD 115200UL  // build option: -DPENTABOT_BAUD=1000000UL for 1 Mbaud (serial0.cpp checks it)
#endif

namespace pentabot {
namespace board {

// 8N1 at PENTABOT_BAUD with U2X; enables the receive interrupt.
void serial_begin();

namespace detail {
extern volatile uint8_t g_rx[256];
extern volatile uint8_t g_rx_head;
extern volatile uint8_t g_rx_tail;
}  // namespace detail

// Next received byte into *b; false when the receive ring is empty. Inline: it runs for
// every received byte (a call would cost a fifth of a byte time at 1 Mbaud).
__attribute__((always_inline)) inline bool serial_read(uint8_t* b) {
  const uint8_t tail = detail::g_rx_tail;
  if (tail == detail::g_rx_head) return false;
  *b = detail::g_rx[tail];
  detail::g_rx_tail = static_cast<uint8_t>(tail + 1);
  return true;
}

// Overrun events since the last call (a run of bytes lost to a full receive ring counts once,
// so does a hardware data overrun); resets to 0.
uint8_t serial_take_overruns();

// Queue up to `len` bytes for transmission without blocking; returns how many were queued.
uint8_t serial_write(const uint8_t* data, uint8_t len);

// Encode one frame (frame.h) straight into the transmit ring, all or nothing: false, with
// nothing queued, when it does not fit.
bool serial_write_frame(uint8_t id, uint8_t seq, const uint8_t* payload, uint8_t len);

// Free bytes in the transmit ring.
uint8_t serial_tx_free();

}  // namespace board
}  // namespace pentabot
