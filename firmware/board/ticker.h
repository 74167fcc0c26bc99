// The 1 kHz tick of the PWM timer (Timer3 overflow): the firmware's millisecond clock and the
// communication watchdog's cut-off, which runs in the interrupt and so does not depend on the
// main loop (as Klipper's max_duration): a hung loop cannot keep the coils driven.
#pragma once

#include <stdint.h>

namespace pentabot {
namespace board {

// Enable the Timer3 overflow interrupt (pwm_begin() has set Timer3 up: one overflow per ms).
void ticker_begin();

// Milliseconds since ticker_begin(); wraps after 49.7 days.
uint32_t ticker_ms();

// Arm the cut-off: at the first tick with (int32_t)(ms - deadline_ms) >= 0 the interrupt
// switches every coil off (pwm_all_off), disarms and remembers it fired. Returns false,
// changing nothing, if it fired and take_fired() has not been called since.
bool ticker_arm_cutoff(uint32_t deadline_ms);
void ticker_disarm_cutoff();
bool ticker_take_fired();  // true once after the cut-off fired

// The main loop calls this every pass. If no pass comes for kLoopHangMs, the interrupt
// switches the coils off and marks the hang for the next boot's reset cause (the hardware
// watchdog resets the board ~60 ms after the last pass).
void ticker_note_pass();
constexpr uint8_t kLoopHangMs = 20;
}  // namespace board
}  // namespace pentabot
