#include "protocol.h"

#include <Arduino.h>
#include <math.h>
#include <string.h>

#include "config.h"
#include "control.h"
#include "crc16.h"
#include "hal.h"

static const uint16_t kMaxFrame = HEDRA_MAX_PAYLOAD + 7;
static const uint16_t kStatusPayload = 8 + 10 * HEDRA_MOTOR_COUNT;

static uint8_t s_rx[kMaxFrame];
static uint16_t s_rx_len;
static uint32_t s_last_byte_ms;
static uint8_t s_tx[kStatusPayload + 7];

// Little-endian field access.
static inline uint16_t get_u16(const uint8_t *p) { return (uint16_t)p[0] | ((uint16_t)p[1] << 8); }
static inline uint32_t get_u32(const uint8_t *p)
{
  return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}
static inline float get_f32(const uint8_t *p)
{
  const uint32_t u = get_u32(p);
  float f;
  memcpy(&f, &u, sizeof f);
  return f;
}
static inline void put_u16(uint8_t *p, uint16_t v)
{
  p[0] = (uint8_t)v;
  p[1] = (uint8_t)(v >> 8);
}
static inline void put_u32(uint8_t *p, uint32_t v)
{
  put_u16(p, (uint16_t)v);
  put_u16(p + 2, (uint16_t)(v >> 16));
}

static void send_frame(uint8_t type, uint8_t seq, uint16_t len)
{
  // The payload is already in s_tx[5 ..].
  s_tx[0] = FRAME_START;
  put_u16(s_tx + 1, len);
  s_tx[3] = type;
  s_tx[4] = seq;
  put_u16(s_tx + 5 + len, crc16(s_tx + 1, 4 + len));
  Serial.write(s_tx, 7 + len);
}

static void send_ack(uint8_t seq, uint8_t type)
{
  s_tx[5] = type;
  send_frame(MSG_ACK, seq, 1);
}

static void send_nack(uint8_t seq, uint8_t type, uint8_t reason)
{
  s_tx[5] = type;
  s_tx[6] = reason;
  send_frame(MSG_NACK, seq, 2);
}

static void send_hello(uint8_t seq)
{
  uint8_t *p = s_tx + 5;
  p[0] = HEDRA_PROTOCOL_VERSION;
  p[1] = HEDRA_FW_MAJOR;
  p[2] = HEDRA_FW_MINOR;
  p[3] = HEDRA_FW_PATCH;
  p[4] = HEDRA_MOTOR_COUNT;
  put_u16(p + 5, HEDRA_COUNTS_PER_REV);
  put_u16(p + 7, HEDRA_LOOP_HZ);
  put_u16(p + 9, g_board.watchdog_ms);
  send_frame(MSG_HELLO, seq, 11);
}

static void send_status(uint8_t seq)
{
  uint8_t *p = s_tx + 5;
  put_u32(p, millis());
  p[4] = board_flags();
  p[5] = HEDRA_MOTOR_COUNT;
  put_u16(p + 6, g_board.rx_errors);
  p += 8;
  for (uint8_t m = 0; m < HEDRA_MOTOR_COUNT; m++, p += 10) {
    const Motor &mo = g_motor[m];
    put_u32(p, (uint32_t)mo.position);
    put_u16(p + 4, (uint16_t)mo.velocity);
    put_u16(p + 6, mo.current_ma);
    p[8] = mo.faults;
    p[9] = motor_state_bits(m);
  }
  send_frame(MSG_STATUS, seq, kStatusPayload);
}

// Mask of u64 in a payload: false when it names a motor the board does not have.
static bool parse_mask(const uint8_t *p, uint8_t *mask)
{
  for (uint8_t i = 0; i < 8; i++) {
    uint8_t allowed = 0;
    if (i * 8 < HEDRA_MOTOR_COUNT) {
      const uint8_t n = HEDRA_MOTOR_COUNT - i * 8;
      allowed = n >= 8 ? 0xFF : (uint8_t)((1u << n) - 1);
    }
    if (p[i] & ~allowed) return false;
  }
  *mask = p[0];
  return true;
}

static bool valid_gain(float x) { return x >= 0.0f && !isinf(x); }  // false for NaN too

static uint8_t handle_set_targets(uint8_t seq, const uint8_t *p, uint16_t len)
{
  if (len < 2) return NACK_BAD_LENGTH;
  const uint8_t flags = p[0];
  const uint8_t n = p[1];
  if (n != HEDRA_MOTOR_COUNT) return NACK_BAD_LENGTH;
  const bool speeds = flags & 0x01;
  const bool currents = flags & 0x02;
  const uint16_t want = 2 + 4 * n + (speeds ? 2 * n : 0) + (currents ? 2 * n : 0);
  if (len != want) return NACK_BAD_LENGTH;
  const uint8_t *t = p + 2;
  for (uint8_t m = 0; m < n; m++) {
    const int32_t target = (int32_t)get_u32(t + 4 * m);
    if (target < g_motor[m].min_pos || target > g_motor[m].max_pos) return NACK_OUT_OF_RANGE;
  }
  const uint8_t *s = t + 4 * n;
  const uint8_t *c = s + (speeds ? 2 * n : 0);
  for (uint8_t m = 0; m < n; m++) {
    Motor &mo = g_motor[m];
    mo.target = (int32_t)get_u32(t + 4 * m);
    mo.frame_speed = speeds ? get_u16(s + 2 * m) : 0;
    mo.frame_current = currents ? get_u16(c + 2 * m) : 0;
    motor_limits_changed(m);
  }
  send_status(seq);
  return 0;
}

static uint8_t handle_mask(uint8_t type, uint8_t seq, const uint8_t *p, uint16_t len)
{
  if (len != 8) return NACK_BAD_LENGTH;
  uint8_t mask;
  if (!parse_mask(p, &mask)) {
    // A stop is never refused: DISABLE ignores bits of motors the board does not have.
    if (type != MSG_DISABLE) return NACK_BAD_MOTOR;
    mask = p[0] & (uint8_t)((1u << HEDRA_MOTOR_COUNT) - 1);
  }
  for (uint8_t m = 0; m < HEDRA_MOTOR_COUNT; m++) {
    if (!(mask & (1u << m))) continue;
    if (type == MSG_ENABLE && g_motor[m].faults) return NACK_FAULT_LATCHED;
    if (type == MSG_ZERO && g_motor[m].enabled) return NACK_OUT_OF_RANGE;
  }
  for (uint8_t m = 0; m < HEDRA_MOTOR_COUNT; m++) {
    if (!(mask & (1u << m))) continue;
    switch (type) {
      case MSG_ENABLE:
        if (!g_motor[m].enabled) motor_enable(m);  // an enabled motor keeps its target
        break;
      case MSG_DISABLE: motor_disable(m); break;
      case MSG_ZERO: motor_zero(m); break;
      case MSG_CLEAR_FAULTS: motor_clear_faults(m); break;
      default: break;
    }
  }
  if (type == MSG_CLEAR_FAULTS) g_board.board_flags_latched &= (uint8_t)~BOARD_FLAG_WATCHDOG;
  send_ack(seq, type);
  return 0;
}

static uint8_t handle_set_gains(uint8_t seq, const uint8_t *p, uint16_t len)
{
  if (len != 17) return NACK_BAD_LENGTH;
  const uint8_t motor = p[0];
  if (motor != 0xFF && motor >= HEDRA_MOTOR_COUNT) return NACK_BAD_MOTOR;
  const float kp = get_f32(p + 1), ki = get_f32(p + 5), kd = get_f32(p + 9);
  const float il = get_f32(p + 13);
  if (!valid_gain(kp) || !valid_gain(ki) || !valid_gain(kd) || !valid_gain(il)) {
    return NACK_OUT_OF_RANGE;
  }
  for (uint8_t m = 0; m < HEDRA_MOTOR_COUNT; m++) {
    if (motor != 0xFF && motor != m) continue;
    Motor &mo = g_motor[m];
    mo.kp = kp;
    mo.ki = ki;
    mo.kd = kd;
    mo.i_limit = il;
    motor_gains_changed(m);
  }
  send_ack(seq, MSG_SET_GAINS);
  return 0;
}

static uint8_t handle_set_limits(uint8_t seq, const uint8_t *p, uint16_t len)
{
  if (len != 13) return NACK_BAD_LENGTH;
  const uint8_t motor = p[0];
  if (motor != 0xFF && motor >= HEDRA_MOTOR_COUNT) return NACK_BAD_MOTOR;
  const int32_t lo = (int32_t)get_u32(p + 1), hi = (int32_t)get_u32(p + 5);
  if (lo > hi) return NACK_OUT_OF_RANGE;
  const uint16_t speed = get_u16(p + 9), current = get_u16(p + 11);
  for (uint8_t m = 0; m < HEDRA_MOTOR_COUNT; m++) {
    if (motor != 0xFF && motor != m) continue;
    Motor &mo = g_motor[m];
    mo.min_pos = lo;
    mo.max_pos = hi;
    mo.max_speed = speed;
    mo.max_current = current;
    motor_limits_changed(m);
    // The board never moves past a travel limit: pull a stored target inside.
    if (mo.target < lo) mo.target = lo;
    if (mo.target > hi) mo.target = hi;
  }
  send_ack(seq, MSG_SET_LIMITS);
  return 0;
}

static uint8_t handle_set_watchdog(uint8_t seq, const uint8_t *p, uint16_t len)
{
  if (len != 2) return NACK_BAD_LENGTH;
  const uint16_t ms = get_u16(p);
  if (ms < HEDRA_WATCHDOG_MIN_MS || ms > HEDRA_WATCHDOG_MAX_MS) return NACK_OUT_OF_RANGE;
  g_board.watchdog_ms = ms;
  send_ack(seq, MSG_SET_WATCHDOG);
  return 0;
}

static void handle_frame(uint8_t type, uint8_t seq, const uint8_t *p, uint16_t len)
{
  uint8_t reason = 0;
  switch (type) {
    case MSG_HELLO_REQ:
      if (len != 0) {
        reason = NACK_BAD_LENGTH;
      } else {
        send_hello(seq);
      }
      break;
    case MSG_GET_STATUS:
      if (len != 0) {
        reason = NACK_BAD_LENGTH;
      } else {
        send_status(seq);
      }
      break;
    case MSG_SET_TARGETS: reason = handle_set_targets(seq, p, len); break;
    case MSG_ENABLE:
    case MSG_DISABLE:
    case MSG_ZERO:
    case MSG_CLEAR_FAULTS: reason = handle_mask(type, seq, p, len); break;
    case MSG_SET_GAINS: reason = handle_set_gains(seq, p, len); break;
    case MSG_SET_LIMITS: reason = handle_set_limits(seq, p, len); break;
    case MSG_SET_WATCHDOG: reason = handle_set_watchdog(seq, p, len); break;
    default: reason = NACK_UNKNOWN_TYPE; break;
  }
  if (reason) send_nack(seq, type, reason);
}

static void count_rx_error()
{
  if (g_board.rx_errors != 0xFFFF) g_board.rx_errors++;
}

static void drop(uint16_t n)
{
  memmove(s_rx, s_rx + n, s_rx_len - n);
  s_rx_len -= n;
}

// Whether a complete frame with a valid CRC starts at a later start byte of the buffer:
// then the partial frame at its head had its LEN corrupted and would hold that frame back.
static bool whole_frame_after_start()
{
  for (uint16_t j = 1; j + 7 <= s_rx_len; j++) {
    if (s_rx[j] != FRAME_START) continue;
    const uint16_t len = get_u16(s_rx + j + 1);
    if (len > HEDRA_MAX_PAYLOAD || j + len + 7 > s_rx_len) continue;
    if (crc16(s_rx + j + 1, 4 + len) == get_u16(s_rx + j + 5 + len)) return true;
  }
  return false;
}

// Finds and handles every complete frame in the buffer (PROTOCOL.md "Parsing and
// resynchronisation").
static void parse(uint32_t now_ms)
{
  for (;;) {
    uint16_t skip = 0;
    while (skip < s_rx_len && s_rx[skip] != FRAME_START) skip++;
    if (skip) drop(skip);
    if (s_rx_len < 3) return;
    const uint16_t len = get_u16(s_rx + 1);
    if (len > HEDRA_MAX_PAYLOAD) {
      count_rx_error();
      drop(1);
      continue;
    }
    if (s_rx_len < len + 7) {
      if (!whole_frame_after_start()) return;
      count_rx_error();  // given up like a frame failing its CRC
      drop(1);
      continue;
    }
    const uint16_t crc = get_u16(s_rx + 5 + len);
    if (crc16(s_rx + 1, 4 + len) != crc) {
      count_rx_error();
      drop(1);
      continue;
    }
    control_frame_received(now_ms);
    handle_frame(s_rx[3], s_rx[4], s_rx + 5, len);
    drop(len + 7);
  }
}

void protocol_init()
{
  s_rx_len = 0;
  s_last_byte_ms = 0;
}

void protocol_send_boot_hello() { send_hello(0); }

void protocol_poll(uint32_t now_ms)
{
  if (s_rx_len > 0 && !Serial.available() &&
      (uint32_t)(now_ms - s_last_byte_ms) >= HEDRA_PARTIAL_TIMEOUT_MS) {
    s_rx_len = 0;  // a partial frame waited too long for its next byte
  }
  bool got = false;
  while (s_rx_len < kMaxFrame && Serial.available()) {
    s_rx[s_rx_len++] = (uint8_t)Serial.read();
    got = true;
  }
  if (got) {
    s_last_byte_ms = now_ms;
    parse(now_ms);
  }
}
