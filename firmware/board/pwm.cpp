// Timer3/Timer4 fast-PWM setup and the per-channel duty and direction writes.
#include "pwm.h"

#include <avr/io.h>
#include <util/atomic.h>


namespace pentabot {
namespace board {
namespace detail {

uint16_t g_counts[5];
bool g_reverse[5];

}  // namespace detail

using detail::g_counts;
using detail::g_reverse;
using detail::set_bit;
constexpr uint16_t kTop = detail::kTop;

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

}  // namespace board
}  // namespace pentabot
