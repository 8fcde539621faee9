#include "encoder.h"

#include <util/atomic.h>

volatile int32_t g_enc_count[HEDRA_MOTOR_COUNT];
volatile uint8_t g_enc_state[HEDRA_MOTOR_COUNT];
volatile uint16_t g_enc_invalid[HEDRA_MOTOR_COUNT];

int32_t encoder_read(uint8_t m)
{
  int32_t v;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { v = g_enc_count[m]; }
  return v;
}

void encoder_write(uint8_t m, int32_t counts)
{
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { g_enc_count[m] = counts; }
}
