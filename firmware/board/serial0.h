// UART0 (the USB serial port of the Mega) with interrupt-driven receive and transmit rings.
#pragma once

#include <stdint.h>

#ifndef PENTABOT_BAUD
#define PENTABOT_BAUD 115200UL  // build option: -DPENTABOT_BAUD=1000000UL for 1 Mbaud
#endif

namespace pentabot {
namespace board {

// 8N1 at PENTABOT_BAUD with U2X; enables the receive interrupt.
void serial_begin();

// Next received byte into *b; false when the receive ring is empty.
bool serial_read(uint8_t* b);

// Bytes lost since the last call (receive ring full or hardware data overrun); resets to 0.
uint8_t serial_take_overruns();

// Queue up to `len` bytes for transmission without blocking; returns how many were queued.
uint8_t serial_write(const uint8_t* data, uint8_t len);

// Free bytes in the transmit ring.
uint8_t serial_tx_free();

}  // namespace board
}  // namespace pentabot
