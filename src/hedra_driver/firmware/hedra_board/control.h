// Per-motor state, the fixed-rate position loop, fault detection and the watchdog.
#ifndef HEDRA_CONTROL_H
#define HEDRA_CONTROL_H

#include <stdint.h>
#include "config.h"

enum {
  FAULT_DRIVER = 0x01,
  FAULT_OVERCURRENT = 0x02,
  FAULT_STALL = 0x04,
  FAULT_TRAVEL_LIMIT = 0x08,
  FAULT_WATCHDOG = 0x10,
  FAULT_ENCODER = 0x20,
};

enum { BOARD_FLAG_WATCHDOG = 0x01, BOARD_FLAG_FAULT = 0x02 };
enum { STATE_ENABLED = 0x01, STATE_AT_TARGET = 0x02 };

struct Motor {
  // Configuration.
  float kp, ki, kd, i_limit;
  float i_bound;         // i_limit / ki (0 when ki = 0)
  float lead;            // 1 / kp: the setpoint stays this close to the position (0: no bound)
  int32_t min_pos, max_pos;
  uint16_t max_speed, max_current;
  // Command.
  int32_t target;
  uint16_t frame_speed, frame_current;  // per-SET_TARGETS overrides, 0 = use limits
  // Effective limits (motor_limits_changed): setpoint step per period, current and 1/current.
  float speed_step;
  uint16_t eff_current;
  float inv_current;
  bool enabled;
  uint8_t faults;
  // Loop state.
  float setpoint;
  float integral;
  float prev_error;
  float current_scale;   // 0..1, reduced while current is above the limit
  int32_t position;      // latest sample
  int16_t velocity;      // counts/s
  uint16_t current_ma;
  uint16_t overcurrent_ticks;
  uint16_t stall_ticks;
  int32_t stall_pos;
  int32_t vel_hist[HEDRA_VEL_WINDOW];
  float duty;
};

extern Motor g_motor[HEDRA_MOTOR_COUNT];

struct Board {
  uint16_t watchdog_ms;
  uint32_t last_frame_ms;
  bool watchdog_armed;     // re-armed by every valid frame, disarmed when it trips
  uint8_t board_flags_latched;  // BOARD_FLAG_WATCHDOG until CLEAR_FAULTS
  uint16_t rx_errors;
  uint32_t loop_count;     // position-loop iterations since reset
  uint16_t loop_overruns;  // ticks missed because the previous step was late
};

extern Board g_board;

void control_init();
// Runs the position loop of every motor once; called at HEDRA_LOOP_HZ.
void control_step();
// Watchdog check; called from the main loop.
void control_watchdog(uint32_t now_ms);
// A valid frame arrived.
void control_frame_received(uint32_t now_ms);

void motor_enable(uint8_t m);
void motor_disable(uint8_t m);
void motor_fault(uint8_t m, uint8_t bits);
// Clears the latched bits whose cause is gone; never re-enables.
void motor_clear_faults(uint8_t m);
void motor_zero(uint8_t m);
// After kp/ki/kd/i_limit changed: recomputes the integrator bound, resets the integrator.
void motor_gains_changed(uint8_t m);
// After max_speed/max_current or the per-frame overrides changed.
void motor_limits_changed(uint8_t m);
uint8_t motor_state_bits(uint8_t m);
uint8_t board_flags();

#endif  // HEDRA_CONTROL_H
