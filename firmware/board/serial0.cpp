// UART0 driver: RX ISR into a 256-byte ring (overruns counted), TX ring drained by UDRE.
// Replaces Arduino's HardwareSerial (never referenced, so its ISRs are not linked).
#include "serial0.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "frame.h"

namespace pentabot {
namespace board {
namespace detail {

// 256-entry rings indexed by uint8_t: the index wraps by itself, no modulo. One slot is
// kept empty to tell full from empty. Head is written by the producer only, tail by the
// consumer only, so single-byte index reads need no lock.
volatile uint8_t g_rx[256];
volatile uint8_t g_rx_head;
volatile uint8_t g_rx_tail;

}  // namespace detail

namespace {

using detail::g_rx;
using detail::g_rx_head;
using detail::g_rx_tail;

volatile uint8_t g_rx_lost;      // overrun events not yet taken
volatile bool g_rx_dropping;      // the ring was full for the last byte

volatile uint8_t g_tx[256];
volatile uint8_t g_tx_head;
volatile uint8_t g_tx_tail;

// U2X: UBRR = F_CPU / (8 * baud) - 1, rounded. 1000000 -> 1, 500000 -> 3, 250000 -> 7
// (exact); 115200 -> 16 (2.1 % fast, as Arduino).
constexpr uint16_t kUbrr = static_cast<uint16_t>((F_CPU + 4UL * PENTABOT_BAUD) / (8UL * PENTABOT_BAUD) - 1UL);
constexpr uint32_t kActualBaud = F_CPU / (8UL * (kUbrr + 1UL));
constexpr uint32_t kBaudError = kActualBaud > PENTABOT_BAUD ? kActualBaud - PENTABOT_BAUD : PENTABOT_BAUD - kActualBaud;
// A receiver tolerates ~2 % of total mismatch, both ends together: more than 1 % here leaves
// no room for the other end (230400 would run at 222222, -3.5 %). 115200 is the exception,
// kept as the Arduino default: the Mega's USB bridge (an ATmega16U2 on the same 16 MHz)
// divides it the same way, so both ends run at 117647 and agree.
static_assert(kBaudError * 100UL <= PENTABOT_BAUD || PENTABOT_BAUD == 115200UL,
              "PENTABOT_BAUD is more than 1 % off at 16 MHz with U2X: pick one that divides "
              "16 MHz / 8 (1000000, 500000, 250000, 2000000, 57600, 38400, 9600 ...)");

}  // namespace

void serial_begin() {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    g_rx_head = g_rx_tail = 0;
    g_tx_head = g_tx_tail = 0;
    g_rx_lost = 0;
    g_rx_dropping = false;
    // U2X before UBRR: the hardware does not care, but simavr derives its byte time when
    // UBRR is written, from the U2X it sees then.
    UCSR0A = _BV(U2X0);
    UBRR0 = kUbrr;
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);  // 8 data bits, no parity, 1 stop bit
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
  }
}

uint8_t serial_take_overruns() {
  uint8_t n;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    n = g_rx_lost;
    g_rx_lost = 0;
    g_rx_dropping = false;
  }
  return n;
}

uint8_t serial_tx_free() {
  return static_cast<uint8_t>(g_tx_tail - g_tx_head - 1);
}

namespace {

// The transmit ring from `head` on, indexed like an array: the uint8_t index wraps by itself.
struct TxRingFrom {
  uint8_t head;
  __attribute__((always_inline)) volatile uint8_t& operator[](uint8_t i) { return g_tx[static_cast<uint8_t>(head + i)]; }
};

void start_transmit() {
  // UCSR0B is beyond sbi's reach (read-modify-write) and the UDRE ISR writes it too.
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { UCSR0B |= _BV(UDRIE0); }
}

}  // namespace

bool serial_write_frame(uint8_t id, uint8_t seq, const uint8_t* payload, uint8_t len) {
  const uint8_t n = frame_bytes(len);
  if (len > proto::kMaxRawBytes - proto::kHeaderBytes - proto::kCrcBytes || serial_tx_free() < n) return false;
  TxRingFrom ring{g_tx_head};
  encode_frame_into(ring, id, seq, payload, len);
  g_tx_head = static_cast<uint8_t>(ring.head + n);  // publish the whole frame at once
  start_transmit();
  return true;
}

uint8_t serial_write(const uint8_t* data, uint8_t len) {
  uint8_t n = 0;
  uint8_t head = g_tx_head;
  while (n < len && static_cast<uint8_t>(head + 1) != g_tx_tail) {
    g_tx[head] = data[n++];
    head = static_cast<uint8_t>(head + 1);
  }
  g_tx_head = head;
  if (n != 0) start_transmit();
  return n;
}

}  // namespace board
}  // namespace pentabot

using pentabot::board::g_rx_dropping;
using pentabot::board::g_rx_lost;
using pentabot::board::detail::g_rx;
using pentabot::board::detail::g_rx_head;
using pentabot::board::detail::g_rx_tail;
using pentabot::board::g_tx;
using pentabot::board::g_tx_head;
using pentabot::board::g_tx_tail;

ISR(USART0_RX_vect) {
  // Read the status before UDR0: reading UDR0 clears the data-overrun flag.
  const bool hw_overrun = (UCSR0A & _BV(DOR0)) != 0;
  const uint8_t b = UDR0;
  const uint8_t head = g_rx_head;
  const uint8_t next = static_cast<uint8_t>(head + 1);
  // One count per overrun event: a run of bytes lost to a full ring counts once (g_rx_dropping
  // until a byte fits again); a UART data overrun (bytes lost in hardware) counts once.
  bool lost = hw_overrun;
  if (next == g_rx_tail) {
    lost = lost || !g_rx_dropping;
    g_rx_dropping = true;
  } else {
    g_rx[head] = b;
    g_rx_head = next;
    g_rx_dropping = false;
  }
  if (lost && g_rx_lost != 0xFF) ++g_rx_lost;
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
