// The hardware layer the portable core drives: implemented by the AVR board and the emulator.
#pragma once
#include <stdint.h>

namespace pentabot {

constexpr uint8_t kChannels = 5;
constexpr uint16_t kPwmTop = 1999;  // ICR value: 2000 steps at 1 kHz

struct Hal {
  // counts 0..kPwmTop; reverse selects the H-bridge direction. Called only when a value changes
  // or at begin() (all channels off), so an implementation may write registers directly.
  virtual void set_channel(uint8_t ch, uint16_t counts, bool reverse) = 0;
  virtual uint32_t micros() = 0;  // free-running, wraps
  // Non-blocking: queues up to len bytes, returns how many were queued.
  virtual uint8_t tx_write(const uint8_t* data, uint8_t len) = 0;
  virtual uint8_t tx_free() = 0;  // bytes of TX room
};

}  // namespace pentabot
