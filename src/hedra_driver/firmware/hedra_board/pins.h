// The one pin map of the HEDRA board: Arduino Mega 2560 + two Pololu dual MC33926 motor
// driver carriers (#1213), four Pololu 20D gearmotors with magnetic encoders.
//
// | motor | role    | IN1 = PWM | IN2 = DIR | D2 (outputs on) | EN (awake) | SF (in) | FB  | enc A | enc B |
// |-------|---------|-----------|-----------|-----------------|------------|---------|-----|-------|-------|
// | 0     | cable a0| D6  OC4A  | D22 PA0   | D23 PA1         | D30 PC7    | D34 PC3 | A0  | A8 PK0| A9 PK1|
// | 1     | cable a1| D7  OC4B  | D24 PA2   | D25 PA3         | D31 PC6    | D35 PC2 | A1  | A10   | A11   |
// | 2     | cable a2| D8  OC4C  | D26 PA4   | D27 PA5         | D32 PC5    | D36 PC1 | A2  | A12   | A13   |
// | 3     | gripper | D5  OC3A  | D28 PA6   | D29 PA7         | D33 PC4    | D37 PC0 | A3  | A14   | A15   |
//
// Other pins: D13 (PB7, the LED) is high while the position loop runs (scope it to see the
// loop rate and load). Sim build only, inputs of the simulated plant driven by the simavr
// runner (pulled up, active low): D49..D46 (PL0..PL3) "jam motor m" (blocks the shaft),
// D45..D42 (PL4..PL7) "overload motor m" (an external torque back-drives the shaft).
//
// Carrier wiring assumed: D1 tied to GND; IN1 is driven by 20 kHz PWM (Timer4/Timer3,
// phase correct, TOP 400) and IN2 gives the direction, with the duty inverted in reverse,
// so the bridge alternates drive and brake ("drive-brake" PWM; MC33926 allows 20 kHz on
// IN1/IN2). D2 is the active-high output enable (low = outputs tri-stated): the firmware's
// "H-bridge on/off". EN is held high from power-up so that the chip is awake and SF stays
// meaningful. SF is open drain, active low (internal pull-up). FB is 0.525 V/A into the
// 10-bit ADC at 5 V reference: 9.31 mA per LSB. Encoders: A and B of all four motors on
// port K, pin-change interrupt PCINT2 (PCINT16..23), decoded x4 in one ISR.
#ifndef HEDRA_PINS_H
#define HEDRA_PINS_H

#include <stdint.h>
#include "config.h"

static const uint8_t PIN_PWM[HEDRA_MOTOR_COUNT] = {6, 7, 8, 5};
static const uint8_t PIN_DIR[HEDRA_MOTOR_COUNT] = {22, 24, 26, 28};
static const uint8_t PIN_D2[HEDRA_MOTOR_COUNT] = {23, 25, 27, 29};
static const uint8_t PIN_EN[HEDRA_MOTOR_COUNT] = {30, 31, 32, 33};
static const uint8_t PIN_SF[HEDRA_MOTOR_COUNT] = {34, 35, 36, 37};
static const uint8_t PIN_FB_CHANNEL[HEDRA_MOTOR_COUNT] = {0, 1, 2, 3};  // ADC0..ADC3 = A0..A3
// Encoder A of motor m is PK(2m), B is PK(2m+1) (A8..A15).
#define ENC_PORT_PIN PINK
#define ENC_PORT_DDR DDRK
#define ENC_PORT_OUT PORTK
static const uint8_t PIN_LOOP_LED = 13;
// Simulated plant only.
static const uint8_t PIN_SIM_JAM[HEDRA_MOTOR_COUNT] = {49, 48, 47, 46};
static const uint8_t PIN_SIM_OVERLOAD[HEDRA_MOTOR_COUNT] = {45, 44, 43, 42};

#define HEDRA_PWM_TOP 400   // 16 MHz / (2 * 400) = 20 kHz phase-correct PWM
// 5000 mV / 1023 / 0.525 mV/mA = 9.310 mA/LSB, times 256.
#define HEDRA_FB_MA_PER_LSB_X256 2383

#endif  // HEDRA_PINS_H
