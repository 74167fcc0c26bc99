// The Arduino Mega 2560 pin map of the five H-bridge channels, with the wiring documented.
#pragma once

#include <avr/io.h>
#include <stdint.h>

// Wiring: one L298N-style full bridge per coil (two L298N boards = four channels, a third
// board for the fifth; or any driver with EN/PWM + IN1/IN2 inputs, e.g. L6203, VNH5019's
// INA/INB + PWM):
//
//   Mega pin        bridge input   role
//   PWM pin (below) -> ENA/ENB     1 kHz PWM, high = bridge conducts
//   IN1 pin         -> IN1/IN3     high for forward current (duty > 0)
//   IN2 pin         -> IN2/IN4     high for reverse current (duty < 0)
//   GND             -> GND         common ground with the 60 V supply's return
//
// Remove the ENA/ENB jumpers of an L298N board so EN is driven by the Mega. Off means PWM
// low AND IN1 = IN2 = low: the bridge's outputs float and the coil's current decays through
// the bridge's flyback diodes. Every pin here is an output driven low from the first
// instructions after reset (see boot.cpp), before the Arduino core starts, so the coils are
// off through the whole boot. Between reset and those instructions (and while a bootloader
// runs) the pins are high-impedance inputs: fit 10 kOhm pull-downs on EN, IN1 and IN2.
//
// A BTS7960 (IBT-2) board takes RPWM/LPWM instead of IN1/IN2: wire the PWM pin to both
// R_EN and L_EN, IN1 to RPWM and IN2 to LPWM. The logic levels are the same.
//
//   channel  PWM pin  timer output  port bit   IN1 pin (port)  IN2 pin (port)
//   0        D5       OC3A          PE3        D22 (PA0)       D23 (PA1)
//   1        D2       OC3B          PE4        D24 (PA2)       D25 (PA3)
//   2        D3       OC3C          PE5        D26 (PA4)       D27 (PA5)
//   3        D6       OC4A          PH3        D28 (PA6)       D29 (PA7)
//   4        D7       OC4B          PH4        D30 (PC7)       D31 (PC6)
//
// D13 (PB7, the on-board LED) toggles once per main-loop pass: a scope on it shows the loop
// time, and the simavr harness measures the loop in cycles from it.

namespace pentabot {
namespace pins {

// One channel's registers, by channel number, as compile-time accessors: code templated on
// the channel compiles to single sbi/cbi/sts instructions at fixed addresses (the PWM path
// runs for every set_duties). Members: ocr (OCRnx: high for `ocr + 1` of kPwmTop + 1 timer
// ticks), tccr_a + com_bit (TCCRnA and its COMnx1 bit, which connects the pin to the
// timer), the PWM pin's port/ddr/bit, and the IN1 and IN2 pins'.
template <uint8_t N>
struct Channel;

#define PENTABOT_CHANNEL(N, OCR, TCCRA, COM, PWM_PORT, PWM_DDR, PWM_BIT, IN1_PORT, IN1_DDR, IN1_BIT, IN2_PORT, \
                         IN2_DDR, IN2_BIT)                                                                  \
  template <>                                                                                              \
  struct Channel<N> {                                                                                      \
    static volatile uint16_t& ocr() { return OCR; }                                                        \
    static volatile uint8_t& tccr_a() { return TCCRA; }                                                    \
    static constexpr uint8_t com_bit = COM;                                                                \
    static volatile uint8_t& pwm_port() { return PWM_PORT; }                                               \
    static volatile uint8_t& pwm_ddr() { return PWM_DDR; }                                                 \
    static constexpr uint8_t pwm_bit = PWM_BIT;                                                            \
    static volatile uint8_t& in1_port() { return IN1_PORT; }                                               \
    static volatile uint8_t& in1_ddr() { return IN1_DDR; }                                                 \
    static constexpr uint8_t in1_bit = IN1_BIT;                                                            \
    static volatile uint8_t& in2_port() { return IN2_PORT; }                                               \
    static volatile uint8_t& in2_ddr() { return IN2_DDR; }                                                 \
    static constexpr uint8_t in2_bit = IN2_BIT;                                                            \
  }

// The wiring table above as registers (pwm.cpp drives the channels through it).
PENTABOT_CHANNEL(0, OCR3A, TCCR3A, COM3A1, PORTE, DDRE, PE3, PORTA, DDRA, PA0, PORTA, DDRA, PA1);
PENTABOT_CHANNEL(1, OCR3B, TCCR3A, COM3B1, PORTE, DDRE, PE4, PORTA, DDRA, PA2, PORTA, DDRA, PA3);
PENTABOT_CHANNEL(2, OCR3C, TCCR3A, COM3C1, PORTE, DDRE, PE5, PORTA, DDRA, PA4, PORTA, DDRA, PA5);
PENTABOT_CHANNEL(3, OCR4A, TCCR4A, COM4A1, PORTH, DDRH, PH3, PORTA, DDRA, PA6, PORTA, DDRA, PA7);
PENTABOT_CHANNEL(4, OCR4B, TCCR4A, COM4B1, PORTH, DDRH, PH4, PORTC, DDRC, PC7, PORTC, DDRC, PC6);
#undef PENTABOT_CHANNEL

// f(Num<ch>()) for channel ch 0..4 (nothing for another ch): the generic lambda f gets the
// channel number as a compile-time constant, decltype(n)::value, for Channel<>.
template <uint8_t N>
struct Num {
  static constexpr uint8_t value = N;
};
template <class F>
__attribute__((always_inline)) inline void with_channel(uint8_t ch, F f) {
  switch (ch) {
    case 0: f(Num<0>()); break;
    case 1: f(Num<1>()); break;
    case 2: f(Num<2>()); break;
    case 3: f(Num<3>()); break;
    case 4: f(Num<4>()); break;
    default: break;
  }
}

// The same pins as per-port masks, for the boot code: it runs in .init3, before .data is
// copied to RAM, so it cannot read the table above. Keep both in step with the wiring table.
constexpr uint8_t kPortEPwmMask = _BV(PE3) | _BV(PE4) | _BV(PE5);
constexpr uint8_t kPortHPwmMask = _BV(PH3) | _BV(PH4);
constexpr uint8_t kPortADirMask = 0xFF;                  // PA0..PA7: IN1/IN2 of channels 0..3
constexpr uint8_t kPortCDirMask = _BV(PC7) | _BV(PC6);   // IN1/IN2 of channel 4
constexpr uint8_t kLoopPinMask = _BV(PB7);

}  // namespace pins
}  // namespace pentabot
