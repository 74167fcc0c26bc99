// What the boot code (boot.cpp, .init3) leaves for the firmware: the reset cause, and the
// hardware watchdog that records its own time-out so the cause survives a bootloader.
#pragma once

#include <stdint.h>

// The protocol's reset_cause bits (PORF bit 0, EXTRF 1, BORF 2, WDRF 3, JTRF 4: the MCUSR
// layout). MCUSR itself when it reached the firmware (no bootloader, or one that leaves it);
// otherwise (the stock stk500v2 bootloader clears it) from the RAM marker: watchdog when the
// ticker interrupt recorded a hung loop, external when RAM kept the marker of a running
// firmware (reset pin, DTR auto-reset), power_on when the marker was gone.
extern uint8_t pentabot_reset_cause_at_boot;

// Start the hardware watchdog (system reset mode, ~60 ms; the main loop feeds it).
void pentabot_watchdog_begin();

// Record that the main loop hung, in RAM that survives the reset the watchdog will do: the
// next boot reports reset_cause watchdog even when a bootloader cleared MCUSR. Called by the
// ticker interrupt when the loop stopped passing (ticker.cpp).
void pentabot_mark_loop_hung();
