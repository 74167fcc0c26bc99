// The first code after reset (.init3, before the C runtime and the Arduino core): coils off,
// reset cause saved, watchdog disabled; and the RAM marker that carries a watchdog reset's
// cause past a bootloader that clears MCUSR.
#include "boot.h"

#include <avr/io.h>
#include <avr/wdt.h>

#include "pins.h"

namespace {

// Marker values: improbable as power-on RAM content, distinct from each other.
constexpr uint32_t kMarkerRunning = 0x50B07A11UL;
constexpr uint32_t kMarkerWatchdog = 0x50B0D06EUL;
constexpr uint8_t kPowerOn = 0x01, kExternal = 0x02, kWatchdog = 0x08;  // MCUSR bit positions

}  // namespace

// .noinit: neither the C runtime's .bss clearing (.init4, after this) nor a reset erases it.
// It sits above the firmware's .data/.bss, far below the stack, so the stk500v2 bootloader
// (a few globals at the bottom of RAM, its buffers on the stack at the top) leaves it alone.
uint8_t pentabot_reset_cause_at_boot __attribute__((section(".noinit")));
volatile uint32_t pentabot_boot_marker __attribute__((section(".noinit")));

extern "C" void pentabot_boot_init3() __attribute__((naked, used, section(".init3")));

// Runs inline between .init2 (stack and r1 = 0 set up) and .init4; naked: no prologue and
// no ret, execution falls through to the next init section.
extern "C" void pentabot_boot_init3() {
  // Coils off before anything else: PWM and direction pins become outputs driven low.
  PORTE &= static_cast<uint8_t>(~pentabot::pins::kPortEPwmMask);
  DDRE |= pentabot::pins::kPortEPwmMask;
  PORTH &= static_cast<uint8_t>(~pentabot::pins::kPortHPwmMask);
  DDRH |= pentabot::pins::kPortHPwmMask;
  PORTA &= static_cast<uint8_t>(~pentabot::pins::kPortADirMask);
  DDRA |= pentabot::pins::kPortADirMask;
  PORTC &= static_cast<uint8_t>(~pentabot::pins::kPortCDirMask);
  DDRC |= pentabot::pins::kPortCDirMask;
  // After a watchdog reset WDRF keeps the watchdog running (at its shortest period): it
  // must be cleared before wdt_disable() can stop it, or old Mega bootloaders and this
  // firmware would reset forever.
  const uint8_t mcusr = MCUSR & 0x1F;
  MCUSR = 0;
  wdt_disable();
  const uint32_t marker = pentabot_boot_marker;
  uint8_t cause = mcusr;
  if (cause == 0) {
    cause = marker == kMarkerWatchdog ? kWatchdog : marker == kMarkerRunning ? kExternal : kPowerOn;
  }
  pentabot_reset_cause_at_boot = cause;
  pentabot_boot_marker = kMarkerRunning;
}

void pentabot_watchdog_begin() { wdt_enable(WDTO_60MS); }

void pentabot_mark_loop_hung() { pentabot_boot_marker = kMarkerWatchdog; }
