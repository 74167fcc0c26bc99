// UART0 driver: RX ISR into a 256-byte ring (overruns counted), TX ring drained by UDRE.
// Replaces Arduino's HardwareSerial (never referenced, so its ISRs are not linked).
#include "serial0.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

namespace pentabot {
namespace board {
namespace {

// 256-entry rings indexed by uint8_t: the index wraps by itself, no modulo. One slot is
// kept empty to tell full from empty. Head is written by the producer only, tail by the
// consumer only, so single-byte index reads need no lock.
volatile uint8_t g_rx[256];
volatile uint8_t g_rx_head;
volatile uint8_t g_rx_tail;
volatile uint8_t g_rx_lost;

volatile uint8_t g_tx[256];
volatile uint8_t g_tx_head;
volatile uint8_t g_tx_tail;

// U2X: UBRR = F_CPU / (8 * baud) - 1, rounded. 115200 -> 16 (2.1 % fast, as Arduino);
// 1000000 -> 1 (exact).
constexpr uint16_t kUbrr = static_cast<uint16_t>((F_CPU + 4UL * PENTABOT_BAUD) / (8UL * PENTABOT_BAUD) - 1UL);

}  // namespace

void serial_begin() {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    g_rx_head = g_rx_tail = 0;
    g_tx_head = g_tx_tail = 0;
    g_rx_lost = 0;
    // U2X before UBRR: the hardware does not care, but simavr derives its byte time when
    // UBRR is written, from the U2X it sees then.
    UCSR0A = _BV(U2X0);
    UBRR0 = kUbrr;
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);  // 8 data bits, no parity, 1 stop bit
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
  }
}

bool serial_read(uint8_t* b) {
  const uint8_t tail = g_rx_tail;
  if (tail == g_rx_head) return false;
  *b = g_rx[tail];
  g_rx_tail = static_cast<uint8_t>(tail + 1);
  return true;
}

uint8_t serial_take_overruns() {
  uint8_t n;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    n = g_rx_lost;
    g_rx_lost = 0;
  }
  return n;
}

uint8_t serial_tx_free() {
  return static_cast<uint8_t>(g_tx_tail - g_tx_head - 1);
}

uint8_t serial_write(const uint8_t* data, uint8_t len) {
  uint8_t n = 0;
  uint8_t head = g_tx_head;
  while (n < len && static_cast<uint8_t>(head + 1) != g_tx_tail) {
    g_tx[head] = data[n++];
    head = static_cast<uint8_t>(head + 1);
  }
  g_tx_head = head;
  if (n != 0) {
    // UCSR0B is beyond sbi's reach (read-modify-write) and the UDRE ISR writes it too.
    ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { UCSR0B |= _BV(UDRIE0); }
  }
  return n;
}

}  // namespace board
}  // namespace pentabot

using pentabot::board::g_rx;
using pentabot::board::g_rx_head;
using pentabot::board::g_rx_lost;
using pentabot::board::g_rx_tail;
using pentabot::board::g_tx;
using pentabot::board::g_tx_head;
using pentabot::board::g_tx_tail;

ISR(USART0_RX_vect) {
  // Read the status before UDR0: reading UDR0 clears the data-overrun flag.
  const bool hw_overrun = (UCSR0A & _BV(DOR0)) != 0;
  const uint8_t b = UDR0;
  const uint8_t head = g_rx_head;
  const uint8_t next = static_cast<uint8_t>(head + 1);
  if (hw_overrun && g_rx_lost != 0xFF) ++g_rx_lost;
  if (next == g_rx_tail) {
    if (g_rx_lost != 0xFF) ++g_rx_lost;
    return;
  }
  g_rx[head] = b;
  g_rx_head = next;
}

ISR(USART0_UDRE_vect) {
  const uint8_t tail = g_tx_tail;
  if (tail == g_tx_head) {
    UCSR0B &= static_cast<uint8_t>(~_BV(UDRIE0));
    return;
  }
  UDR0 = g_tx[tail];
  g_tx_tail = static_cast<uint8_t>(tail + 1);
}
