// Timer3/Timer4 fast-PWM setup and the per-channel duty and direction writes.
#include "pwm.h"

#include <avr/io.h>
#include <util/atomic.h>

#include "pins.h"

namespace pentabot {
namespace board {
namespace {

constexpr uint16_t kTop = 1999;     // ICR: 2000 timer ticks per period
constexpr uint16_t kFull = kTop + 1;  // == pentabot::kPwmTop (core/hal.h), checked in main.cpp

// What each channel shows now, so repeated commands cost no register writes.
uint16_t g_counts[5];
bool g_reverse[5];

__attribute__((always_inline)) inline void set_bit(volatile uint8_t& reg, uint8_t bit, bool on) {
  if (on) {
    reg |= _BV(bit);
  } else {
    reg &= static_cast<uint8_t>(~_BV(bit));
  }
}

}  // namespace

void pwm_all_off() {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    // Disconnect every compare output first: the pins fall back to PORT, which is low.
    TCCR3A &= static_cast<uint8_t>(~(_BV(COM3A1) | _BV(COM3A0) | _BV(COM3B1) | _BV(COM3B0) |
                                     _BV(COM3C1) | _BV(COM3C0)));
    TCCR4A &= static_cast<uint8_t>(~(_BV(COM4A1) | _BV(COM4A0) | _BV(COM4B1) | _BV(COM4B0)));
    PORTE &= static_cast<uint8_t>(~pins::kPortEPwmMask);
    PORTH &= static_cast<uint8_t>(~pins::kPortHPwmMask);
    PORTA &= static_cast<uint8_t>(~pins::kPortADirMask);
    PORTC &= static_cast<uint8_t>(~pins::kPortCDirMask);
    // Inside the block: the timer interrupt calls this too, and pwm_set reads these.
    for (uint8_t ch = 0; ch < 5; ++ch) {
      g_counts[ch] = 0;
      g_reverse[ch] = false;
    }
  }
}

void pwm_begin() {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    for (uint8_t ch = 0; ch < 5; ++ch) {
      pins::with_channel(ch, [](auto n) {
        using C = pins::Channel<decltype(n)::value>;
        set_bit(C::pwm_port(), C::pwm_bit, false);
        set_bit(C::pwm_ddr(), C::pwm_bit, true);
        set_bit(C::in1_port(), C::in1_bit, false);
        set_bit(C::in1_ddr(), C::in1_bit, true);
        set_bit(C::in2_port(), C::in2_bit, false);
        set_bit(C::in2_ddr(), C::in2_bit, true);
      });
    }
    // Stop the timers while they are reprogrammed (the Arduino core's init() set them to
    // 8-bit phase-correct PWM).
    TCCR3B = 0;
    TCCR4B = 0;
    // Mode 14 (WGM 1110): WGMn1 in TCCRnA, WGMn3|WGMn2 in TCCRnB. COM bits 0: outputs off.
    TCCR3A = _BV(WGM31);
    TCCR4A = _BV(WGM41);
    ICR3 = kTop;
    ICR4 = kTop;
    OCR3A = 0;
    OCR3B = 0;
    OCR3C = 0;
    OCR4A = 0;
    OCR4B = 0;
    TCNT3 = 0;
    TCNT4 = 0;
    // Prescaler 8 (CSn1). Both timers start in the same instruction pair, nearly in phase.
    TCCR3B = _BV(WGM33) | _BV(WGM32) | _BV(CS31);
    TCCR4B = _BV(WGM43) | _BV(WGM42) | _BV(CS41);
  }
  for (uint8_t ch = 0; ch < 5; ++ch) {
    g_counts[ch] = 0;
    g_reverse[ch] = false;
  }
}

namespace {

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

}  // namespace

void pwm_set(uint8_t ch, uint16_t counts, bool reverse) {
  if (counts > kFull) counts = kFull;
  if (counts == 0) reverse = false;  // off is off: both direction pins low
  // g_counts/g_reverse are read and written with interrupts off: the timer interrupt's
  // cut-off may zero them any time.
  const uint8_t sreg = SREG;
  cli();
  pins::with_channel(ch, [=](auto n) { channel_set<decltype(n)::value>(counts, reverse); });  // ch >= 5: nothing
  SREG = sreg;
}

}  // namespace board
}  // namespace pentabot
