// Wire protocol v1 (PROTOCOL.md): frame parser with resynchronisation, request handlers,
// replies.
#ifndef HEDRA_PROTOCOL_H
#define HEDRA_PROTOCOL_H

#include <stdint.h>

enum {
  MSG_HELLO_REQ = 0x01,
  MSG_SET_TARGETS = 0x02,
  MSG_ENABLE = 0x03,
  MSG_DISABLE = 0x04,
  MSG_ZERO = 0x05,
  MSG_SET_GAINS = 0x06,
  MSG_SET_LIMITS = 0x07,
  MSG_GET_STATUS = 0x08,
  MSG_CLEAR_FAULTS = 0x09,
  MSG_SET_WATCHDOG = 0x0A,
  MSG_ACK = 0x80,
  MSG_HELLO = 0x81,
  MSG_STATUS = 0x82,
  MSG_NACK = 0x83,
};

enum {
  NACK_UNKNOWN_TYPE = 1,
  NACK_BAD_LENGTH = 2,
  NACK_BAD_MOTOR = 3,
  NACK_OUT_OF_RANGE = 4,
  NACK_FAULT_LATCHED = 5,
};

#define FRAME_START 0xA5

void protocol_init();
// Sends the unsolicited boot HELLO (SEQ 0).
void protocol_send_boot_hello();
// Reads what the UART has received and handles complete frames.
void protocol_poll(uint32_t now_ms);

#endif  // HEDRA_PROTOCOL_H
