// Arduino Mega 2560 entry points: wires the portable core to the board (PWM, UART0, clock)
// and runs the non-blocking main loop under the AVR hardware watchdog. Between its passes the
// CPU sleeps (idle mode: timers and UART run), woken by interrupts.
#include <Arduino.h>
#include <avr/sleep.h>
#include <avr/wdt.h>

#include "boot.h"
#include "core_impl.h"
#include "hal.h"
#include "pins.h"
#include "pwm.h"
#include "serial0.h"
#include "ticker.h"

static_assert(pentabot::kChannels == 5, "the board wires exactly five channels (pins.h)");
static_assert(pentabot::kPwmTop == 2000, "pwm.cpp programs ICR = 1999: 2000 ticks, 1 kHz at 16 MHz / 8");

namespace {

// Bytes handed to the core per pass, and at most one frame (its 0x00 delimiter ends the
// pass's feeding): a burst of queued frames is spread over passes, so no pass does the work
// (dispatch + reply encoding) of more than one frame.
constexpr uint8_t kMaxBytesPerPass = 64;

// The core's hardware layer as plain inline calls (no virtual dispatch: the core is a
// template on it, core.h), so LTO inlines them into the set_duties path.
struct AvrHal {
  __attribute__((always_inline)) void set_channel(uint8_t ch, uint16_t counts, bool reverse) {
    pentabot::board::pwm_set(ch, counts, reverse);
  }
  uint32_t millis() { return pentabot::board::ticker_ms(); }
  bool tx_frame(uint8_t id, uint8_t seq, const uint8_t* payload, uint8_t len) {
    return pentabot::board::serial_write_frame(id, seq, payload, len);
  }
  bool arm_cutoff(uint32_t deadline_ms) { return pentabot::board::ticker_arm_cutoff(deadline_ms); }
  void disarm_cutoff() { pentabot::board::ticker_disarm_cutoff(); }
  bool take_cutoff_fired() { return pentabot::board::ticker_take_fired(); }
};

AvrHal g_hal;
pentabot::BasicCore<AvrHal> g_core(g_hal);

// Sleep until there is work: a complete frame (or a full-ish ring) to decode, or the 1 ms
// tick. Any interrupt wakes the CPU; one that brings no work (a byte in mid-frame, a sent
// byte) costs only its ISR and this check. sei() and sleep_cpu() are back to back: the
// instruction after sei always runs first, so an interrupt that makes work between the
// check and the sleep wakes the CPU at once instead of being slept through.
void idle_until_work() {
  for (;;) {
    cli();
    if (pentabot::board::serial_rx_ready() || pentabot::board::ticker_take_tick_locked()) break;
    sleep_enable();
    sei();
    sleep_cpu();
    sleep_disable();
  }
  sei();
}

}  // namespace

void setup() {
  // The Arduino core's init() started Timer0 (millis/micros, an interrupt every 1.024 ms)
  // and Timers 1, 2, 5 for analogWrite: none is used here, so each is stopped: fewer
  // wake-ups from sleep (and less for simavr to simulate).
  TIMSK0 = 0;
  TCCR0B = 0;
  TCCR1B = 0;
  TCCR2B = 0;
  TCCR5B = 0;
  pentabot::board::pwm_begin();
  pentabot::board::ticker_begin();
  pentabot::board::serial_begin();
  set_sleep_mode(SLEEP_MODE_IDLE);
  // A lone delimiter first: the host drops whatever half frame a reset cut off, instead of
  // losing the first frame of this boot to a CRC error.
  const uint8_t delimiter = 0;
  pentabot::board::serial_write(&delimiter, 1);
  g_core.begin(pentabot_reset_cause_at_boot);
  DDRB |= pentabot::pins::kLoopPinMask;
  // The hardware watchdog (boot.cpp, 60 ms): a hung loop gets its coils cut by the ticker's
  // cut-off within the communication timeout, by the ticker's hang check after 20 ms, and
  // the board reset at 60 ms. Far above the worst healthy pass.
  pentabot_watchdog_begin();
}

// The passes, one after every 1 ms tick and every complete frame; each one's duration (sleep
// excluded) goes to the core's worst_loop_us. loop() never returns: Arduino's main() would
// otherwise pay loop()'s register saves and restores (~100 cycles) on every pass.
void loop() {
  for (;;) {
    const pentabot::board::PassClock start = pentabot::board::ticker_now();
    PINB = pentabot::pins::kLoopPinMask;  // writing 1 to PINx toggles: pass heartbeat on D13
    pentabot::board::ticker_note_pass();

    for (uint8_t lost = pentabot::board::serial_take_overruns(); lost != 0; --lost) {
      g_core.note_rx_overrun();
    }
    // Through one frame's end at most: the rest waits for the next pass.
    pentabot::board::serial_drain([](const pentabot::board::RxRing& ring, uint8_t& tail, uint8_t head) {
      return g_core.feed_ring(ring, tail, head, kMaxBytesPerPass);
    });
    g_core.poll();

    if (g_core.healthy()) {
      wdt_reset();
    } else {
      // Coils off now; the starved watchdog then resets the board into a clean boot.
      pentabot::board::pwm_all_off();
    }
    g_core.note_loop_time_us(pentabot::board::ticker_us_since(start));
    idle_until_work();
  }
}
