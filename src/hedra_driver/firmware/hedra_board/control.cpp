#include "control.h"

#include <math.h>
#include <string.h>

#include "hal.h"

Motor g_motor[HEDRA_MOTOR_COUNT];
Board g_board;

static uint8_t s_vel_index;

static const float kDt = 1.0f / HEDRA_LOOP_HZ;
// The setpoint slows into its target: at most HEDRA_APPROACH_RATE x the distance left per
// second (a first-order approach, 50 ms), so the motor arrives without overshoot.
static const float kApproachStep = HEDRA_APPROACH_RATE * kDt;
static const uint16_t kOvercurrentTicks = (uint32_t)HEDRA_OVERCURRENT_MS * HEDRA_LOOP_HZ / 1000;
static const uint16_t kStallTicks = (uint32_t)HEDRA_STALL_MS * HEDRA_LOOP_HZ / 1000;

void control_init()
{
  memset(g_motor, 0, sizeof(g_motor));
  memset(&g_board, 0, sizeof(g_board));
  for (uint8_t m = 0; m < HEDRA_MOTOR_COUNT; m++) {
    Motor &mo = g_motor[m];
    mo.kp = HEDRA_DEFAULT_KP;
    mo.ki = HEDRA_DEFAULT_KI;
    mo.kd = HEDRA_DEFAULT_KD;
    mo.i_limit = HEDRA_DEFAULT_ILIMIT;
    motor_gains_changed(m);
    mo.min_pos = HEDRA_DEFAULT_MIN_POS;
    mo.max_pos = HEDRA_DEFAULT_MAX_POS;
    mo.max_speed = HEDRA_DEFAULT_MAX_SPEED;
    mo.max_current = HEDRA_DEFAULT_MAX_CURRENT;
    mo.current_scale = 1.0f;
    motor_limits_changed(m);
    hal_drive(m, false, 0.0f);
  }
  g_board.watchdog_ms = HEDRA_DEFAULT_WATCHDOG_MS;
  g_board.watchdog_armed = true;  // from reset, as if a frame had just arrived
  g_board.last_frame_ms = 0;
  s_vel_index = 0;
}

static inline uint16_t effective(uint16_t frame_value, uint16_t limit)
{
  // A per-frame value may lower the SET_LIMITS value, never raise it.
  return (frame_value != 0 && frame_value < limit) ? frame_value : limit;
}

void motor_limits_changed(uint8_t m)
{
  Motor &mo = g_motor[m];
  mo.speed_step = effective(mo.frame_speed, mo.max_speed) * kDt;
  mo.eff_current = effective(mo.frame_current, mo.max_current);
  mo.inv_current = mo.eff_current ? 1.0f / mo.eff_current : 0.0f;
}

void motor_gains_changed(uint8_t m)
{
  Motor &mo = g_motor[m];
  mo.i_bound = mo.ki > 0.0f ? mo.i_limit / mo.ki : 0.0f;
  mo.lead = mo.kp > 0.0f ? 1.0f / mo.kp : 0.0f;
  mo.integral = 0.0f;
}

void motor_fault(uint8_t m, uint8_t bits)
{
  Motor &mo = g_motor[m];
  mo.faults |= bits;
  motor_disable(m);
}

void motor_enable(uint8_t m)
{
  Motor &mo = g_motor[m];
  const int32_t pos = hal_encoder_read(m);
  mo.position = pos;
  mo.target = pos;
  mo.setpoint = (float)pos;
  mo.integral = 0.0f;
  mo.prev_error = 0.0f;
  mo.current_scale = 1.0f;
  mo.overcurrent_ticks = 0;
  mo.stall_ticks = 0;
  mo.duty = 0.0f;
  mo.enabled = true;
  hal_drive(m, true, 0.0f);
}

void motor_disable(uint8_t m)
{
  Motor &mo = g_motor[m];
  mo.enabled = false;
  mo.duty = 0.0f;
  mo.integral = 0.0f;
  hal_drive(m, false, 0.0f);
}

void motor_clear_faults(uint8_t m)
{
  Motor &mo = g_motor[m];
  uint8_t keep = 0;
  if (hal_sf_probe(m)) keep |= FAULT_DRIVER;
  const int32_t pos = hal_encoder_read(m);
  if (pos < mo.min_pos - HEDRA_TRAVEL_MARGIN || pos > mo.max_pos + HEDRA_TRAVEL_MARGIN) {
    keep |= FAULT_TRAVEL_LIMIT;
  }
  if (hal_current_ma(m) > mo.max_current) keep |= FAULT_OVERCURRENT;
  mo.faults &= keep;
  mo.overcurrent_ticks = 0;
  mo.stall_ticks = 0;
}

void motor_zero(uint8_t m)
{
  Motor &mo = g_motor[m];
  hal_encoder_write(m, 0);
  mo.position = 0;
  mo.target = 0;
  mo.setpoint = 0.0f;
  for (uint8_t i = 0; i < HEDRA_VEL_WINDOW; i++) mo.vel_hist[i] = 0;
  mo.velocity = 0;
}

uint8_t motor_state_bits(uint8_t m)
{
  const Motor &mo = g_motor[m];
  uint8_t s = mo.enabled ? STATE_ENABLED : 0;
  const int32_t e = mo.target - mo.position;
  if (e <= HEDRA_AT_TARGET_COUNTS && e >= -HEDRA_AT_TARGET_COUNTS) s |= STATE_AT_TARGET;
  return s;
}

uint8_t board_flags()
{
  uint8_t f = g_board.board_flags_latched;
  for (uint8_t m = 0; m < HEDRA_MOTOR_COUNT; m++) {
    if (g_motor[m].faults) f |= BOARD_FLAG_FAULT;
  }
  return f;
}

void control_frame_received(uint32_t now_ms)
{
  g_board.last_frame_ms = now_ms;
  g_board.watchdog_armed = true;
}

void control_watchdog(uint32_t now_ms)
{
  if (!g_board.watchdog_armed) return;
  if ((uint32_t)(now_ms - g_board.last_frame_ms) < g_board.watchdog_ms) return;
  g_board.watchdog_armed = false;  // trips again only after a valid frame re-armed it
  g_board.board_flags_latched |= BOARD_FLAG_WATCHDOG;
  for (uint8_t m = 0; m < HEDRA_MOTOR_COUNT; m++) {
    if (g_motor[m].enabled) g_motor[m].faults |= FAULT_WATCHDOG;
    motor_disable(m);
  }
}

static void sample(uint8_t m, uint8_t vel_index)
{
  Motor &mo = g_motor[m];
  const int32_t pos = hal_encoder_read(m);
  const int32_t step = pos - mo.position;
  mo.position = pos;
  // Velocity over the last HEDRA_VEL_WINDOW periods.
  const int32_t old = mo.vel_hist[vel_index];
  mo.vel_hist[vel_index] = pos;
  int32_t v = (pos - old) * (HEDRA_LOOP_HZ / HEDRA_VEL_WINDOW);
  if (v > 32767) v = 32767;
  if (v < -32767) v = -32767;
  mo.velocity = (int16_t)v;
  mo.current_ma = hal_current_ma(m);

  uint8_t f = 0;
  if (step > HEDRA_ENCODER_JUMP || step < -HEDRA_ENCODER_JUMP) f |= FAULT_ENCODER;
  if (hal_sf_asserted(m)) f |= FAULT_DRIVER;
  if (pos < mo.min_pos - HEDRA_TRAVEL_MARGIN || pos > mo.max_pos + HEDRA_TRAVEL_MARGIN) {
    f |= FAULT_TRAVEL_LIMIT;
  }
  if (f) motor_fault(m, f);
}

static void regulate(uint8_t m)
{
  Motor &mo = g_motor[m];
  // Speed limit: slew the setpoint toward the target, slowing into it (never past it), and
  // keep it within 1/kp of the position (where the duty saturates): a setpoint that ran
  // ahead of a motor that cannot follow would be reached at full speed.
  const float to_go = (float)mo.target - mo.setpoint;
  const float dist = fabsf(to_go);
  float max_step = dist * kApproachStep;
  if (max_step > mo.speed_step) max_step = mo.speed_step;
  if (dist <= max_step || dist <= HEDRA_SNAP_COUNTS) {
    mo.setpoint = (float)mo.target;
  } else if (to_go > 0.0f) {
    mo.setpoint += max_step;
  } else {
    mo.setpoint -= max_step;
  }
  if (mo.lead > 0.0f) {
    const float pos = (float)mo.position;
    if (mo.setpoint > pos + mo.lead) mo.setpoint = pos + mo.lead;
    if (mo.setpoint < pos - mo.lead) mo.setpoint = pos - mo.lead;
  }

  // PID on the position error, duty in -1..1.
  const float e = mo.setpoint - (float)mo.position;
  const float de = (e - mo.prev_error) * HEDRA_LOOP_HZ;
  mo.prev_error = e;
  float integral = mo.integral;
  if (mo.ki > 0.0f) {
    // Integrate while holding the target, not while moving to it (that wound up into an
    // overshoot); the held value carries over to the next move.
    if (mo.setpoint == (float)mo.target) integral += e * kDt;
    const float lim = mo.i_bound;   // i_limit / ki: |ki * integral| <= i_limit
    if (integral > lim) integral = lim;
    if (integral < -lim) integral = -lim;
  } else {
    integral = 0.0f;
  }
  float u = mo.kp * e;  // the unused terms cost nothing (AVR floats are slow)
  if (mo.ki > 0.0f) u += mo.ki * integral;
  if (mo.kd > 0.0f) u += mo.kd * de;
  bool saturated = false;
  if (u >= 1.0f || u <= -1.0f) {
    saturated = true;
    // Anti-windup: do not integrate further into saturation.
    if ((u > 0.0f) == (e > 0.0f)) integral = mo.integral;
    u = (u > 0.0f) ? 1.0f : -1.0f;
  }
  mo.integral = integral;

  // Current limit: an integral controller on the duty scale holds the current at 90 % of
  // max_current at most (so that a limited motor does not sit at the OVERCURRENT threshold).
  const uint16_t max_current = mo.eff_current;
  if (max_current == 0) {
    mo.current_scale = 0.0f;  // a 0 mA limit allows no drive
  } else {
    mo.current_scale += 0.05f * (0.9f - (float)mo.current_ma * mo.inv_current);
    if (mo.current_scale > 1.0f) mo.current_scale = 1.0f;
    if (mo.current_scale < 0.0f) mo.current_scale = 0.0f;
  }
  mo.duty = u * mo.current_scale;

  // Fault timers.
  if (mo.current_ma > max_current) {
    if (++mo.overcurrent_ticks >= kOvercurrentTicks) {
      motor_fault(m, FAULT_OVERCURRENT);
      return;
    }
  } else {
    mo.overcurrent_ticks = 0;
  }
  if (saturated) {
    const int32_t moved = mo.position - mo.stall_pos;
    if (mo.stall_ticks == 0 || moved >= HEDRA_STALL_COUNTS || moved <= -HEDRA_STALL_COUNTS) {
      mo.stall_pos = mo.position;
      mo.stall_ticks = 1;
    } else if (++mo.stall_ticks >= kStallTicks) {
      motor_fault(m, FAULT_STALL);
      return;
    }
  } else {
    mo.stall_ticks = 0;
  }
  hal_drive(m, true, mo.duty);
}

void control_step()
{
  const uint8_t vi = s_vel_index;
  s_vel_index = (uint8_t)((vi + 1) % HEDRA_VEL_WINDOW);
  for (uint8_t m = 0; m < HEDRA_MOTOR_COUNT; m++) {
    sample(m, vi);
    if (g_motor[m].enabled) regulate(m);
  }
  g_board.loop_count++;
}
