// x4 quadrature decoding shared by the real encoder ISR and the simulated plant.
#ifndef HEDRA_ENCODER_H
#define HEDRA_ENCODER_H

#include <stdint.h>
#include "config.h"

extern volatile int32_t g_enc_count[HEDRA_MOTOR_COUNT];
extern volatile uint8_t g_enc_state[HEDRA_MOTOR_COUNT];   // last AB (bit1 = A, bit0 = B)
extern volatile uint16_t g_enc_invalid[HEDRA_MOTOR_COUNT];  // both channels changed at once

// Feed the new AB state of motor m (call with interrupts disabled or from the ISR).
static inline void encoder_update(uint8_t m, uint8_t ab)
{
  // Index: old state << 2 | new state. +1 for A leading B, -1 for B leading A.
  static const int8_t kStep[16] = {0, -1, 1, 2, 1, 0, 2, -1, -1, 2, 0, 1, 2, 1, -1, 0};
  const int8_t s = kStep[(g_enc_state[m] << 2) | ab];
  g_enc_state[m] = ab;
  if (s == 2) {
    if (g_enc_invalid[m] != 0xFFFF) g_enc_invalid[m]++;
  } else {
    g_enc_count[m] += s;
  }
}

int32_t encoder_read(uint8_t m);
void encoder_write(uint8_t m, int32_t counts);

#endif  // HEDRA_ENCODER_H
