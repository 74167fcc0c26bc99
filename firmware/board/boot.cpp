// The first code after reset (.init3, before the C runtime and the Arduino core): coils off,
// reset cause saved, watchdog disabled.
#include "boot.h"

#include <avr/io.h>
#include <avr/wdt.h>

#include "pins.h"

// .noinit: the C runtime's .bss clearing (in .init4, after this) must not erase it.
uint8_t pentabot_reset_cause_at_boot __attribute__((section(".noinit")));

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
  pentabot_reset_cause_at_boot = MCUSR;
  MCUSR = 0;
  wdt_disable();
}
