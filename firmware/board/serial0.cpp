// UART0 driver: RX ISR into a 256-byte ring (overruns and frame ends counted), TX ring drained
// by the UDRE interrupt.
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
// consumer only, so single-byte index reads need no lock. The ring bytes themselves are
// plain memory, ordered against the index by compiler barriers (serial0.h): volatile bytes
// would cost a reload on every COBS step.
uint8_t g_rx[256] __attribute__((aligned(256)));  // aligned: the ISR's pointer is (ring page, index)
volatile uint8_t g_rx_head;
volatile uint8_t g_rx_tail;
volatile uint8_t g_rx_frames;
uint8_t g_rx_frames_taken;
uint8_t g_tx[256] __attribute__((aligned(256)));
volatile uint8_t g_tx_head;
volatile uint8_t g_tx_tail;

}  // namespace detail

namespace {

using detail::g_rx;
using detail::g_rx_head;
using detail::g_rx_tail;
using detail::g_rx_frames;
using detail::g_rx_frames_taken;
using detail::g_tx;
using detail::g_tx_head;
using detail::g_tx_tail;

volatile uint8_t g_rx_lost;      // overrun events not yet taken
volatile bool g_rx_dropping;      // the ring was full for the last byte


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
    g_rx_frames = g_rx_frames_taken = 0;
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
  if (g_rx_lost == 0) return 0;  // the common case, without the atomic block (dropping is false then)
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

using detail::start_transmit;

uint8_t serial_write(const uint8_t* data, uint8_t len) {
  uint8_t n = 0;
  uint8_t head = g_tx_head;
  while (n < len && static_cast<uint8_t>(head + 1) != g_tx_tail) {
    g_tx[head] = data[n++];
    head = static_cast<uint8_t>(head + 1);
  }
  detail::barrier();
  g_tx_head = head;
  if (n != 0) start_transmit();
  return n;
}

}  // namespace board
}  // namespace pentabot

using pentabot::board::g_rx_dropping;
using pentabot::board::g_rx_lost;
using pentabot::board::detail::g_rx;
using pentabot::board::detail::g_rx_frames;
using pentabot::board::detail::g_rx_head;
using pentabot::board::detail::g_rx_tail;
using pentabot::board::detail::g_tx;
using pentabot::board::detail::g_tx_head;
using pentabot::board::detail::g_tx_tail;

// Both UART interrupts in assembly: they run for every byte (at 1 Mbaud one every 160 cycles),
// and the compiler's versions save registers they never need (~90 and ~47 cycles; these ~60
// and ~40, entry and reti included). The rings are 256-aligned, so a slot's address is the
// ring's page in ZH and the index in ZL. r1 is not assumed zero (an interrupt may land
// between a MUL and the compiler's clr r1).
//
// RX, as C: lost = UART data overrun; if the ring is full { lost |= !dropping; dropping = 1 }
// else { ring[head++] = byte; if (byte == 0) ++frames; dropping = 0 }; if (lost && g_rx_lost
// != 255) ++g_rx_lost. One count per overrun event: a run of bytes lost to a full ring counts
// once; a UART data overrun (bytes lost in hardware) counts once. UCSR0A is read before UDR0:
// reading UDR0 clears the overrun flag.
ISR(USART0_RX_vect, ISR_NAKED) {
  __asm__ __volatile__(
      "push r24\n\t"
      "in r24, __SREG__\n\t"
      "push r24\n\t"
      "push r25\n\t"
      "push r30\n\t"
      "push r31\n\t"
      "lds r25, %[ucsra]\n\t"
      "lds r24, %[udr]\n\t"
      "lds r30, %[head]\n\t"
      "lds r31, %[tail]\n\t"
      "inc r30\n\t"
      "cp r30, r31\n\t"
      "breq 3f\n\t"             // full
      "dec r30\n\t"
      "ldi r31, hi8(%[ring])\n\t"
      "st Z, r24\n\t"
      "inc r30\n\t"
      "sts %[head], r30\n\t"
      "tst r24\n\t"
      "brne 1f\n\t"
      "lds r31, %[frames]\n\t"
      "inc r31\n\t"
      "sts %[frames], r31\n\t"
      "1: ldi r31, 0\n\t"
      "sts %[dropping], r31\n\t"
      "2: sbrs r25, %[dor]\n\t"  // lost = UART overrun
      "rjmp 5f\n\t"
      "4: lds r31, %[lost]\n\t"   // lost: count it, saturating
      "cpi r31, 0xFF\n\t"
      "breq 5f\n\t"
      "inc r31\n\t"
      "sts %[lost], r31\n\t"
      "5: pop r31\n\t"
      "pop r30\n\t"
      "pop r25\n\t"
      "pop r24\n\t"
      "out __SREG__, r24\n\t"
      "pop r24\n\t"
      "reti\n\t"
      "3: lds r31, %[dropping]\n\t"  // full: the first byte of a run is the event
      "tst r31\n\t"
      "brne 2b\n\t"
      "ldi r31, 1\n\t"
      "sts %[dropping], r31\n\t"
      "rjmp 4b\n\t"
      :
      : [ucsra] "i"(&UCSR0A), [udr] "i"(&UDR0), [head] "i"(&g_rx_head), [tail] "i"(&g_rx_tail),
        [ring] "i"(g_rx), [frames] "i"(&g_rx_frames), [dropping] "i"(&g_rx_dropping), [lost] "i"(&g_rx_lost),
        [dor] "n"(DOR0));
}

// TX, as C: if (tail == head) UDRIE0 off (ring empty) else UDR0 = ring[tail++].
ISR(USART0_UDRE_vect, ISR_NAKED) {
  __asm__ __volatile__(
      "push r24\n\t"
      "in r24, __SREG__\n\t"
      "push r24\n\t"
      "push r30\n\t"
      "push r31\n\t"
      "lds r30, %[tail]\n\t"
      "lds r24, %[head]\n\t"
      "cp r30, r24\n\t"
      "breq 2f\n\t"
      "ldi r31, hi8(%[ring])\n\t"
      "ld r24, Z\n\t"
      "sts %[udr], r24\n\t"
      "inc r30\n\t"
      "sts %[tail], r30\n\t"
      "1: pop r31\n\t"
      "pop r30\n\t"
      "pop r24\n\t"
      "out __SREG__, r24\n\t"
      "pop r24\n\t"
      "reti\n\t"
      "2: lds r24, %[ucsrb]\n\t"
      "andi r24, %[no_udrie]\n\t"
      "sts %[ucsrb], r24\n\t"
      "rjmp 1b\n\t"
      :
      : [tail] "i"(&g_tx_tail), [head] "i"(&g_tx_head), [ring] "i"(g_tx), [udr] "i"(&UDR0),
        [ucsrb] "i"(&UCSR0B), [no_udrie] "n"(0xFF & ~_BV(UDRIE0)));
}
