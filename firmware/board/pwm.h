// The five H-bridge outputs: 1 kHz fast PWM on Timer3/Timer4 plus two direction pins each.
#pragma once

#include <stdint.h>

namespace pentabot {
namespace board {

// Program Timer3 and Timer4 for mode 14 fast PWM, TOP = ICR = 1999, prescaler 8:
// 16 MHz / 8 / 2000 = exactly 1 kHz with 2000 steps. Every output starts off.
void pwm_begin();

// Drive channel `ch`: high for `counts` of 2000 timer ticks each period (counts 0 = pin held
// low with the timer disconnected, so no one-tick spike; 2000 = high all period), direction
// pins per `reverse`. counts above 2000 are treated as 2000. Writes only what changed.
void pwm_set(uint8_t ch, uint16_t counts, bool reverse);

// Every PWM and direction pin low at once (faults, boot, the timer interrupt's cut-off); safe
// to call from anywhere, interrupts included.
void pwm_all_off();

}  // namespace board
}  // namespace pentabot
