// Build-time constants of the HEDRA board firmware (protocol v1, PROTOCOL.md).
#ifndef HEDRA_CONFIG_H
#define HEDRA_CONFIG_H

#include <stdint.h>

#define HEDRA_PROTOCOL_VERSION 1
#define HEDRA_FW_MAJOR 0
#define HEDRA_FW_MINOR 1
#define HEDRA_FW_PATCH 0

#define HEDRA_MOTOR_COUNT 4       // a0 a1 a2 (arm cables), 3 = gripper
// Pololu 20D: 20 counts per motor revolution (both edges of both channels), 156:1 gearbox.
#define HEDRA_COUNTS_PER_REV 3120
#define HEDRA_LOOP_HZ 500         // position loop rate (Timer1 tick)
#define HEDRA_BAUD 115200

// Largest payload accepted: SET_TARGETS with speed and current limits for 4 motors is
// 2 + 8 * 4 = 34 B; anything up to 64 B is parsed (and NACKed if wrong), longer frames are
// dropped as a bad length (PROTOCOL.md allows a board a smaller maximum).
#define HEDRA_MAX_PAYLOAD 64
#define HEDRA_PARTIAL_TIMEOUT_MS 50

// Defaults (PROTOCOL.md "Defaults").
#define HEDRA_DEFAULT_KP 0.01f
#define HEDRA_DEFAULT_KI 0.0f
#define HEDRA_DEFAULT_KD 0.0f
#define HEDRA_DEFAULT_ILIMIT 0.3f
#define HEDRA_DEFAULT_MIN_POS (-2000000L)
#define HEDRA_DEFAULT_MAX_POS 2000000L
#define HEDRA_DEFAULT_MAX_SPEED 3000u     // counts/s
#define HEDRA_DEFAULT_MAX_CURRENT 2000u   // mA
#define HEDRA_DEFAULT_WATCHDOG_MS 250u
#define HEDRA_WATCHDOG_MIN_MS 20u
#define HEDRA_WATCHDOG_MAX_MS 5000u

// Fault detection (PROTOCOL.md "Fault bits").
#define HEDRA_OVERCURRENT_MS 100
#define HEDRA_STALL_MS 500
#define HEDRA_STALL_COUNTS 2
#define HEDRA_TRAVEL_MARGIN 50
#define HEDRA_AT_TARGET_COUNTS 2
#define HEDRA_APPROACH_RATE 20.0f  // 1/s: the setpoint's speed limit per count still to go
#define HEDRA_SNAP_COUNTS 0.5f     // the setpoint jumps onto the target from closer than this
// Fastest possible motor speed: the 20D free-runs at about 9000 rpm at 6 V = 3000 counts/s;
// 4000 leaves margin. An encoder step above 4x the motion possible in one loop period
// (4 * 4000 / 500 = 32 counts) is an ENCODER fault.
#define HEDRA_MAX_COUNTS_PER_S 4000L
#define HEDRA_ENCODER_JUMP (4L * HEDRA_MAX_COUNTS_PER_S / HEDRA_LOOP_HZ)

// Velocity: position difference over this many loop periods (20 ms at 500 Hz).
#define HEDRA_VEL_WINDOW 10

#endif  // HEDRA_CONFIG_H
