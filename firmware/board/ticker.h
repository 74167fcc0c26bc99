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

// True once per tick since the last call (the main loop's reason to wake up for its
// millisecond work: the watchdogs, telemetry). Call with interrupts off (idle_until_work).
bool ticker_take_tick_locked();

// A point in time at the PWM timer's resolution (0.5 us), for the main loop's pass time
// without Arduino's micros() (whose Timer0 interrupt is switched off: one wake-up less per ms).
struct PassClock {
  uint32_t ms;
  uint16_t ticks;  // TCNT3, 0..1999 within the ms
};
PassClock ticker_now();
// Microseconds since `start` (saturates at ~60 s; a pass that long is long reset).
uint32_t ticker_us_since(const PassClock& start);
}  // namespace board
}  // namespace pentabot
