// CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final XOR.
#ifndef HEDRA_CRC16_H
#define HEDRA_CRC16_H

#include <stddef.h>
#include <stdint.h>

uint16_t crc16_update(uint16_t crc, const uint8_t *data, size_t n);
static inline uint16_t crc16(const uint8_t *data, size_t n) { return crc16_update(0xFFFF, data, n); }

#endif  // HEDRA_CRC16_H
