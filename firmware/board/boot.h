// What the boot code (boot.cpp, .init3) leaves for the firmware: the reset cause.
#pragma once

#include <stdint.h>

// MCUSR as read at reset: PORF bit 0, EXTRF 1, BORF 2, WDRF 3, JTRF 4, which are exactly
// the protocol's reset_cause bits. (A bootloader that clears MCUSR itself leaves 0 here.)
extern uint8_t pentabot_reset_cause_at_boot;
