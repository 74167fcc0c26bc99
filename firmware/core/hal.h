// The hardware layer the portable core drives: implemented by the AVR board and the emulator.
#pragma once
#include <stdint.h>

namespace pentabot {

constexpr uint8_t kChannels = 5;
// Full drive in duty counts: the PWM timer counts kPwmTop ticks per period (ICR = kPwmTop - 1)
// and a duty of n counts is high for n ticks, so kPwmTop is always on.
constexpr uint16_t kPwmTop = 2000;

struct Hal {
  // counts 0..kPwmTop; reverse selects the H-bridge direction. Called only when a value changes
  // or at begin() (all channels off), so an implementation may write registers directly.
  virtual void set_channel(uint8_t ch, uint16_t counts, bool reverse) = 0;
  virtual uint32_t millis() = 0;  // free-running milliseconds, wraps
  // Non-blocking: queues up to len bytes, returns how many were queued.
  virtual uint8_t tx_write(const uint8_t* data, uint8_t len) = 0;
  virtual uint8_t tx_free() = 0;  // bytes of TX room
  // Queue one whole frame ([id][seq][payload] encoded: frame.h), or nothing and false when
  // it does not fit. The default encodes into a buffer and writes it; a HAL may encode
  // straight into its transmit ring instead (the board does).
  virtual bool tx_frame(uint8_t id, uint8_t seq, const uint8_t* payload, uint8_t len);

  // The cut-off that does not depend on the main loop (the board: its PWM timer interrupt).
  // Armed, it switches every coil off on its own once (int32_t)(millis() - deadline_ms) >= 0,
  // disarms itself and remembers that it fired. arm_cutoff returns false, changing nothing,
  // when it fired and the core has not yet seen it. The defaults suit a HAL without one: the
  // core's own poll() check is then the only cut-off.
  virtual bool arm_cutoff(uint32_t deadline_ms) {
    (void)deadline_ms;
    return true;
  }
  virtual void disarm_cutoff() {}
  virtual bool take_cutoff_fired() { return false; }  // true once after it fired
};

}  // namespace pentabot
