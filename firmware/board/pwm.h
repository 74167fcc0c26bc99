// The five H-bridge outputs: 1 kHz fast PWM on Timer3/Timer4 plus two direction pins each.
#pragma once

#include <avr/io.h>
#include <stdint.h>

#include "pins.h"

namespace pentabot {
namespace board {

// Program Timer3 and Timer4 for mode 14 fast PWM, TOP = ICR = 1999, prescaler 8:
// 16 MHz / 8 / 2000 = exactly 1 kHz with 2000 steps. Every output starts off.
void pwm_begin();

namespace detail {

constexpr uint16_t kTop = 1999;     // ICR: 2000 timer ticks per period
constexpr uint16_t kFull = kTop + 1;  // == pentabot::kPwmTop (core/hal.h), checked in main.cpp

// What each channel shows now, so repeated commands cost no register writes (pwm.cpp).
extern uint16_t g_counts[5];
extern bool g_reverse[5];

__attribute__((always_inline)) inline void set_bit(volatile uint8_t& reg, uint8_t bit, bool on) {
  if (on) {
    reg |= _BV(bit);
  } else {
    reg &= static_cast<uint8_t>(~_BV(bit));
  }
}

// Off, on, full drive, a reversal: everything but a new duty in the same direction. Called
// with interrupts off.
template <uint8_t N>
__attribute__((always_inline)) inline void pwm_change(uint16_t counts, bool reverse) {
  using C = pins::Channel<N>;
  if (counts == 0 || reverse != g_reverse[N] || counts == kFull) {
    // Off, a reversal or full drive: disconnect the timer from the pin first. For off and a
    // reversal the drive is cut before the direction pins change. The compare value in use
    // is only replaced at the next BOTTOM, so a reversal can show the old duty, in the new
    // direction, for the rest of the current period (< 1 ms, < tau).
    C::tccr_a() &= static_cast<uint8_t>(~_BV(C::com_bit));
    set_bit(C::pwm_port(), C::pwm_bit, false);
    // Park the compare at 0 so a later start from off begins with a clean low.
    C::ocr() = 0;
  }
  set_bit(C::in1_port(), C::in1_bit, counts != 0 && !reverse);
  set_bit(C::in2_port(), C::in2_bit, counts != 0 && reverse);
  if (counts == kFull) {
    // Full drive: the pin held high by its port bit, exact (2000 of 2000 ticks) without
    // relying on the compare unit's OCR = TOP corner case.
    set_bit(C::pwm_port(), C::pwm_bit, true);
  } else if (counts != 0) {
    // Non-inverting fast PWM is high for OCR + 1 ticks. OCR is double-buffered and takes
    // effect at the next BOTTOM, so a duty change never produces a runt pulse. Connecting
    // the compare output overrides the port bit.
    C::ocr() = static_cast<uint16_t>(counts - 1);
    C::tccr_a() |= _BV(C::com_bit);
  }
  g_counts[N] = counts;
  g_reverse[N] = reverse;
}

// One channel, its registers at fixed addresses (pins.h).
template <uint8_t N>
__attribute__((always_inline)) inline void channel_set(uint16_t counts, bool reverse) {
  const uint16_t was = g_counts[N];
  const bool same_dir = reverse == g_reverse[N];
  if (same_dir && counts - 1u < kFull - 1u && was - 1u < kFull - 1u) {  // both in 1..kFull-1
    // The common case, a new duty in the same direction: only the compare value changes.
    pins::Channel<N>::ocr() = static_cast<uint16_t>(counts - 1);
    g_counts[N] = counts;
  } else if (counts != was || !same_dir) {
    pwm_change<N>(counts, reverse);
  }
}

}  // namespace detail

// Drive channel `ch`: high for `counts` of 2000 timer ticks each period (counts 0 = pin held
// low with the timer disconnected, so no one-tick spike; 2000 = high all period), direction
// pins per `reverse`. counts above 2000 are treated as 2000. Writes only what changed.
// Inline: the core calls it with a constant channel (its per-channel code is unrolled), so
// the channel's registers fold to fixed addresses and no call or switch is paid per channel.
__attribute__((always_inline)) inline void pwm_set(uint8_t ch, uint16_t counts, bool reverse) {
  if (counts > detail::kFull) counts = detail::kFull;
  if (counts == 0) reverse = false;  // off is off: both direction pins low
  // g_counts/g_reverse are read and written with interrupts off: the timer interrupt's
  // cut-off may zero them any time.
  const uint8_t sreg = SREG;
  __asm__ __volatile__("cli" ::: "memory");
  pins::with_channel(ch, [=](auto n) { detail::channel_set<decltype(n)::value>(counts, reverse); });  // ch >= 5: nothing
  SREG = sreg;
}

// Every PWM and direction pin low at once (faults, boot, the timer interrupt's cut-off); safe
// to call from anywhere, interrupts included.
void pwm_all_off();

}  // namespace board
}  // namespace pentabot
