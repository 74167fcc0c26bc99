// Arduino Mega 2560 entry points: wires the portable core to the board (PWM, UART0, clock)
// and runs the non-blocking main loop under the AVR hardware watchdog.
#include <Arduino.h>
#include <avr/wdt.h>

#include "boot.h"
#include "core.h"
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

class AvrHal final : public pentabot::Hal {
 public:
  void set_channel(uint8_t ch, uint16_t counts, bool reverse) override {
    pentabot::board::pwm_set(ch, counts, reverse);
  }
  uint32_t millis() override { return pentabot::board::ticker_ms(); }
  uint8_t tx_write(const uint8_t* data, uint8_t len) override {
    return pentabot::board::serial_write(data, len);
  }
  uint8_t tx_free() override { return pentabot::board::serial_tx_free(); }
  bool tx_frame(uint8_t id, uint8_t seq, const uint8_t* payload, uint8_t len) override {
    return pentabot::board::serial_write_frame(id, seq, payload, len);
  }
  bool arm_cutoff(uint32_t deadline_ms) override { return pentabot::board::ticker_arm_cutoff(deadline_ms); }
  void disarm_cutoff() override { pentabot::board::ticker_disarm_cutoff(); }
  bool take_cutoff_fired() override { return pentabot::board::ticker_take_fired(); }
};

AvrHal g_hal;
pentabot::Core g_core(g_hal);
uint32_t g_last_pass_us;
bool g_first_pass = true;

}  // namespace

void setup() {
  pentabot::board::pwm_begin();
  pentabot::board::ticker_begin();
  pentabot::board::serial_begin();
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

void loop() {
  const uint32_t now_us = ::micros();
  if (!g_first_pass) g_core.note_loop_time_us(now_us - g_last_pass_us);
  g_first_pass = false;
  g_last_pass_us = now_us;
  PINB = pentabot::pins::kLoopPinMask;  // writing 1 to PINx toggles: loop heartbeat on D13
  pentabot::board::ticker_note_pass();

  for (uint8_t lost = pentabot::board::serial_take_overruns(); lost != 0; --lost) {
    g_core.note_rx_overrun();
  }
  uint8_t b;
  for (uint8_t n = 0; n < kMaxBytesPerPass && pentabot::board::serial_read(&b); ++n) {
    g_core.feed_byte(b);
    if (b == 0) break;  // a frame ended: leave the rest for the next pass
  }
  g_core.poll();

  if (g_core.healthy()) {
    wdt_reset();
  } else {
    // Coils off now; the starved watchdog then resets the board into a clean boot.
    pentabot::board::pwm_all_off();
  }
}
