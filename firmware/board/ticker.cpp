// Timer3 overflow interrupt: millisecond clock and the interrupt-driven cut-off.
#include "ticker.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "boot.h"
#include "pwm.h"

namespace pentabot {
namespace board {
namespace {

volatile uint32_t g_ms;
volatile uint32_t g_deadline_ms;
volatile bool g_armed;
volatile bool g_fired;
volatile uint8_t g_ms_since_pass;
volatile bool g_tick;

}  // namespace

void ticker_begin() {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    g_ms = 0;
    g_armed = false;
    g_fired = false;
    g_tick = false;
    TIFR3 = _BV(TOV3);   // no stale overflow from before
    TIMSK3 |= _BV(TOIE3);
  }
}

uint32_t ticker_ms() {
  uint32_t ms;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { ms = g_ms; }
  return ms;
}

bool ticker_arm_cutoff(uint32_t deadline_ms) {
  bool ok;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    ok = !g_fired;
    if (ok) {
      g_deadline_ms = deadline_ms;
      g_armed = true;
    }
  }
  return ok;
}

void ticker_note_pass() { g_ms_since_pass = 0; }  // one byte: atomic by itself

void ticker_disarm_cutoff() { g_armed = false; }  // one byte: atomic by itself

bool ticker_take_tick_locked() {
  const bool t = g_tick;
  g_tick = false;
  return t;
}

PassClock ticker_now() {
  PassClock c;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    c.ms = g_ms;
    c.ticks = TCNT3;
    // An overflow not yet serviced: TCNT3 already counts in the next millisecond.
    if ((TIFR3 & _BV(TOV3)) && c.ticks < 1000) ++c.ms;
  }
  return c;
}

uint32_t ticker_us_since(const PassClock& start) {
  const PassClock now = ticker_now();
  const uint32_t dms = now.ms - start.ms;
  if (dms >= 60000UL) return dms * 1000UL;
  // 16-bit products where they fit: dms * 1000 and the sub-ms part in 0.5 us ticks
  const int32_t us = (int32_t)(dms < 60 ? (uint32_t)((uint16_t)dms * 1000u) : dms * 1000UL) +
                     ((int16_t)(now.ticks - start.ticks) >> 1);
  return us > 0 ? (uint32_t)us : 0;
}

bool ticker_take_fired() {
  if (!g_fired) return false;  // the common case, without the atomic block
  bool f;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    f = g_fired;
    g_fired = false;
  }
  return f;
}

}  // namespace board
}  // namespace pentabot

using pentabot::board::g_armed;
using pentabot::board::g_deadline_ms;
using pentabot::board::g_fired;
using pentabot::board::g_ms;
using pentabot::board::g_ms_since_pass;
using pentabot::board::g_tick;

// Once per PWM period (TOP = 1999 at 2 MHz: 1 kHz), at TOP.
ISR(TIMER3_OVF_vect) {
  const uint32_t ms = g_ms + 1;
  g_ms = ms;
  g_tick = true;  // wakes the main loop for its per-ms work
  if (g_armed && (int32_t)(ms - g_deadline_ms) >= 0) {
    pentabot::board::pwm_all_off();
    g_armed = false;
    g_fired = true;
  }
  const uint8_t idle = g_ms_since_pass;
  if (idle < 0xFF) g_ms_since_pass = static_cast<uint8_t>(idle + 1);
  if (idle == pentabot::board::kLoopHangMs) {  // once per hang
    pentabot::board::pwm_all_off();
    pentabot_mark_loop_hung();
  }
}
