// Real pins: MC33926 carriers, encoders on PCINT2, current sense on ADC0..3 (pins.h).
#ifndef HEDRA_SIM_PLANT

#include <Arduino.h>
#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "encoder.h"
#include "hal.h"
#include "pins.h"

static volatile uint16_t s_adc[HEDRA_MOTOR_COUNT];

// SF bookkeeping: the MC33926 pulls SF low while D2 is low, so SF means a fault only with the
// outputs on (and settled). Disabled motors are probed: D2 high with IN1 = IN2 = low (brake
// low, no drive) for one loop period, SF read, D2 low again.
static const uint8_t kSfSettleMs = 2;
static const uint8_t kProbeEvery = HEDRA_LOOP_HZ / 40;  // a probe every 25 ms, round robin
static bool s_on[HEDRA_MOTOR_COUNT];
static uint32_t s_on_ms[HEDRA_MOTOR_COUNT];
static bool s_sf_last[HEDRA_MOTOR_COUNT];  // latest trustworthy SF reading (true = fault)
static int8_t s_probing = -1;               // motor whose probe is running
static uint8_t s_probe_ticks, s_probe_next;
static volatile uint8_t s_adc_channel;

static void adc_start(uint8_t channel)
{
  // AVcc reference, right adjusted; ADC0..7 (MUX5 = 0).
  ADMUX = _BV(REFS0) | (channel & 0x07);
  ADCSRB &= (uint8_t)~_BV(MUX5);
  ADCSRA |= _BV(ADSC);
}

// Round-robin over the FB channels, one conversion every 104 us (prescaler 128).
ISR(ADC_vect)
{
  s_adc[s_adc_channel] = ADC;
  s_adc_channel = (uint8_t)((s_adc_channel + 1) % HEDRA_MOTOR_COUNT);
  adc_start(PIN_FB_CHANNEL[s_adc_channel]);
}

// All eight encoder lines are on port K: decode every motor whose lines changed.
ISR(PCINT2_vect)
{
  const uint8_t pins = ENC_PORT_PIN;
  for (uint8_t m = 0; m < HEDRA_MOTOR_COUNT; m++) {
    const uint8_t ab = (uint8_t)((((pins >> (2 * m)) & 1) << 1) | ((pins >> (2 * m + 1)) & 1));
    if (ab != g_enc_state[m]) encoder_update(m, ab);
  }
}

static void set_pwm(uint8_t m, uint16_t value)
{
  switch (m) {
    case 0: OCR4A = value; break;
    case 1: OCR4B = value; break;
    case 2: OCR4C = value; break;
    default: OCR3A = value; break;
  }
}

void hal_init()
{
  for (uint8_t m = 0; m < HEDRA_MOTOR_COUNT; m++) {
    digitalWrite(PIN_D2[m], LOW);   // outputs tri-stated
    pinMode(PIN_D2[m], OUTPUT);
    digitalWrite(PIN_DIR[m], LOW);
    pinMode(PIN_DIR[m], OUTPUT);
    digitalWrite(PIN_PWM[m], LOW);
    pinMode(PIN_PWM[m], OUTPUT);
    pinMode(PIN_SF[m], INPUT_PULLUP);
    digitalWrite(PIN_EN[m], HIGH);  // awake, so SF reports faults
    pinMode(PIN_EN[m], OUTPUT);
  }
  // Timer4 (OC4A/B/C = D6/D7/D8) and Timer3 (OC3A = D5): phase-correct PWM, TOP = ICR,
  // no prescaler: 20 kHz.
  TCCR4A = _BV(COM4A1) | _BV(COM4B1) | _BV(COM4C1) | _BV(WGM41);
  TCCR4B = _BV(WGM43) | _BV(CS40);
  ICR4 = HEDRA_PWM_TOP;
  TCCR3A = _BV(COM3A1) | _BV(WGM31);
  TCCR3B = _BV(WGM33) | _BV(CS30);
  ICR3 = HEDRA_PWM_TOP;
  for (uint8_t m = 0; m < HEDRA_MOTOR_COUNT; m++) set_pwm(m, 0);

  // Encoders: inputs with pull-ups, pin-change interrupt on all of port K.
  ENC_PORT_DDR = 0x00;
  ENC_PORT_OUT = 0xFF;
  const uint8_t pins = ENC_PORT_PIN;
  for (uint8_t m = 0; m < HEDRA_MOTOR_COUNT; m++) {
    g_enc_state[m] = (uint8_t)((((pins >> (2 * m)) & 1) << 1) | ((pins >> (2 * m + 1)) & 1));
  }
  PCMSK2 = 0xFF;
  PCIFR = _BV(PCIF2);
  PCICR |= _BV(PCIE2);

  // Current sense: free-running round robin, interrupt driven.
  s_adc_channel = 0;
  ADCSRA = _BV(ADEN) | _BV(ADIE) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0);
  adc_start(PIN_FB_CHANNEL[0]);
}

int32_t hal_encoder_read(uint8_t m) { return encoder_read(m); }

void hal_encoder_write(uint8_t m, int32_t counts) { encoder_write(m, counts); }

static void outputs_off(uint8_t m)
{
  digitalWrite(PIN_D2[m], LOW);
  set_pwm(m, 0);
  digitalWrite(PIN_DIR[m], LOW);
}

static void outputs_brake(uint8_t m)
{
  set_pwm(m, 0);                  // IN1 low
  digitalWrite(PIN_DIR[m], LOW);  // IN2 low: both outputs low = brake
  digitalWrite(PIN_D2[m], HIGH);
}

void hal_drive(uint8_t m, bool on, float duty)
{
  if ((int8_t)m == s_probing) s_probing = -1;  // the motor's own state wins over a probe
  if (!on) {
    outputs_off(m);
    s_on[m] = false;
    return;
  }
  if (!s_on[m]) {
    s_on[m] = true;
    s_on_ms[m] = millis();
  }
  if (duty > 1.0f) duty = 1.0f;
  if (duty < -1.0f) duty = -1.0f;
  const bool reverse = duty < 0.0f;
  const uint16_t mag = (uint16_t)((reverse ? -duty : duty) * HEDRA_PWM_TOP + 0.5f);
  // Reverse: IN2 high, IN1 low for the drive part, so the PWM value is inverted.
  digitalWrite(PIN_DIR[m], reverse ? HIGH : LOW);
  set_pwm(m, reverse ? (uint16_t)(HEDRA_PWM_TOP - mag) : mag);
  digitalWrite(PIN_D2[m], HIGH);
}

static inline bool sf_pin_low(uint8_t m) { return digitalRead(PIN_SF[m]) == LOW; }

bool hal_sf_asserted(uint8_t m)
{
  if (s_on[m] && (uint32_t)(millis() - s_on_ms[m]) >= kSfSettleMs) s_sf_last[m] = sf_pin_low(m);
  return s_sf_last[m];
}

bool hal_sf_probe(uint8_t m)
{
  if (s_on[m]) return hal_sf_asserted(m);
  if ((int8_t)m == s_probing) s_probing = -1;
  outputs_brake(m);
  delayMicroseconds(1500);
  s_sf_last[m] = sf_pin_low(m);
  outputs_off(m);
  return s_sf_last[m];
}

void hal_plant_step()
{
  // Finish a running probe after one loop period with the outputs on.
  if (s_probing >= 0 && ++s_probe_ticks >= 1) {
    const uint8_t m = (uint8_t)s_probing;
    s_sf_last[m] = sf_pin_low(m);
    outputs_off(m);
    s_probing = -1;
  }
  if (++s_probe_next < kProbeEvery) return;
  s_probe_next = 0;
  static uint8_t next;
  for (uint8_t i = 0; i < HEDRA_MOTOR_COUNT; i++) {
    const uint8_t m = next;
    next = (uint8_t)((next + 1) % HEDRA_MOTOR_COUNT);
    if (!s_on[m]) {
      outputs_brake(m);
      s_probing = (int8_t)m;
      s_probe_ticks = 0;
      return;
    }
  }
}

uint16_t hal_current_ma(uint8_t m)
{
  uint16_t raw;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { raw = s_adc[m]; }
  return (uint16_t)(((uint32_t)raw * HEDRA_FB_MA_PER_LSB_X256) >> 8);  // no division
}

#endif  // !HEDRA_SIM_PLANT
