// Simulated plant for the simavr build (-DHEDRA_SIM_PLANT): simavr does not simulate a
// motor, so each motor is modelled here, integrated once per loop period:
// integrated at 250 Hz (every second loop period):
//   Pololu 20D 156:1 at 6 V: free speed 9000 rpm = 3000 counts/s, stall 1.6 A,
//   mechanical time constant 15 ms (driven), friction equal to 20 mA of motor current
//   (Coulomb, also the breakaway) plus 130 mA at free speed (viscous; free current 0.15 A).
//   duty d (drive-brake PWM): I = I_stall * (d - w / W_free); dw/dt = W_free/(tau I_stall)
//   * (I - friction), w in counts/s. With the outputs tri-stated (disabled) no current
//   flows and friction alone stops the shaft (about 0.15 s from full speed). The encoder count follows the shaft angle and is fed
//   through the same x4 quadrature decoder as the real encoder ISR, one edge at a time.
// The SF pins are read for real (the runner drives them); so are the plant's test inputs
// (pins.h): "jam" blocks the shaft (the loop stalls and draws stall current), "overload"
// applies an external torque worth 2.5 A of motor current that back-drives the shaft (a
// cable pulled hard): the back-driven motor then carries more current than any duty the
// loop can choose limits, which is what OVERCURRENT is for.
#ifdef HEDRA_SIM_PLANT

#include <Arduino.h>
#include <math.h>
#include <util/atomic.h>

#include "config.h"
#include "encoder.h"
#include "hal.h"
#include "pins.h"

static const float kFreeSpeed = 3000.0f;   // counts/s at duty 1
static const float kStallMa = 1600.0f;
static const float kTau = 0.015f;          // s
static const float kFrictionMa = 20.0f;     // Coulomb
static const float kViscousMa = 130.0f;     // at kFreeSpeed
static const float kOverloadMa = 2500.0f;   // external torque of the overload input
// The plant is integrated every second loop period (250 Hz): its float arithmetic would
// otherwise take a third of the MCU that the real board spends on the control loop.
static const uint8_t kPlantDivider = 2;
static const float kDt = (float)kPlantDivider / HEDRA_LOOP_HZ;

struct Plant {
  bool on;
  float duty;
  float speed;     // counts/s
  float angle;     // counts
  float current;   // mA, signed
};

static Plant s_plant[HEDRA_MOTOR_COUNT];
// Gray sequence of AB states for increasing counts (A leads B): 00 10 11 01.
static const uint8_t kGray[4] = {0, 2, 3, 1};

void hal_init()
{
  for (uint8_t m = 0; m < HEDRA_MOTOR_COUNT; m++) {
    s_plant[m] = Plant{false, 0.0f, 0.0f, 0.0f, 0.0f};
    pinMode(PIN_SF[m], INPUT_PULLUP);
    pinMode(PIN_SIM_JAM[m], INPUT_PULLUP);
    pinMode(PIN_SIM_OVERLOAD[m], INPUT_PULLUP);
    g_enc_state[m] = kGray[0];
  }
}

int32_t hal_encoder_read(uint8_t m) { return encoder_read(m); }

void hal_encoder_write(uint8_t m, int32_t counts)
{
  // Re-reference the plant's angle so that the decoder and the shaft agree again.
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
  {
    s_plant[m].angle += (float)(counts - g_enc_count[m]);
    g_enc_count[m] = counts;
    g_enc_state[m] = kGray[(uint8_t)counts & 3];
  }
}

void hal_drive(uint8_t m, bool on, float duty)
{
  s_plant[m].on = on;
  s_plant[m].duty = on ? duty : 0.0f;
  if (!on) s_plant[m].current = 0.0f;  // tri-stated: the winding current dies within ~1 ms
}

// The simulated MC33926 asserts SF only for a fault (the runner's SF line), outputs on or off.
bool hal_sf_asserted(uint8_t m) { return digitalRead(PIN_SF[m]) == LOW; }

bool hal_sf_probe(uint8_t m) { return hal_sf_asserted(m); }

uint16_t hal_current_ma(uint8_t m)
{
  const float i = fabsf(s_plant[m].current);
  return (uint16_t)(i > 65535.0f ? 65535.0f : i);
}

static void step_motor(uint8_t m)
{
  Plant &p = s_plant[m];
  const bool jammed = digitalRead(PIN_SIM_JAM[m]) == LOW;
  // Constants folded so that each step costs few AVR float operations.
  static const float kStallPerSpeed = kStallMa / kFreeSpeed;            // mA per count/s
  static const float kLossPerSpeed = (kStallMa + kViscousMa) / kFreeSpeed;
  static const float kSpeedPerMa = kFreeSpeed / (kTau * kStallMa) * kDt;  // (count/s) per mA
  float drive;  // net torque as motor current after viscous and Coulomb friction
  if (p.on) {
    p.current = kStallMa * p.duty - kStallPerSpeed * p.speed;
    drive = kStallMa * p.duty - kLossPerSpeed * p.speed;
  } else {
    p.current = 0.0f;
    drive = -(kLossPerSpeed - kStallPerSpeed) * p.speed;
  }
  if (digitalRead(PIN_SIM_OVERLOAD[m]) == LOW) drive -= kOverloadMa;
  if (p.speed > 0.0f) {
    drive -= kFrictionMa;
  } else if (p.speed < 0.0f) {
    drive += kFrictionMa;
  } else if (drive > kFrictionMa) {
    drive -= kFrictionMa;
  } else if (drive < -kFrictionMa) {
    drive += kFrictionMa;
  } else {
    drive = 0.0f;  // static friction holds the shaft
  }
  const float old = p.speed;
  p.speed += kSpeedPerMa * drive;
  // Friction stops the shaft, it never reverses it.
  if ((old > 0.0f && p.speed < 0.0f) || (old < 0.0f && p.speed > 0.0f)) p.speed = 0.0f;
  if (jammed) p.speed = 0.0f;
  p.angle += p.speed * kDt;
  // Quadrature edges, one at a time, until the decoder has caught up with the shaft.
  const int32_t shaft = (int32_t)floorf(p.angle);
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE)
  {
    while (g_enc_count[m] != shaft) {
      const int32_t next = g_enc_count[m] + (shaft > g_enc_count[m] ? 1 : -1);
      encoder_update(m, kGray[(uint8_t)next & 3]);
    }
  }
}

void hal_plant_step()
{
  static uint8_t phase;
  if (++phase < kPlantDivider) return;
  phase = 0;
  for (uint8_t m = 0; m < HEDRA_MOTOR_COUNT; m++) step_motor(m);
}

#endif  // HEDRA_SIM_PLANT
