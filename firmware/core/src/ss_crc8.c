/* CRC-8/SAE-J1850, bitwise: a frame is 9 bytes, so a 256-byte table would cost more flash than
 * the loop costs time. */
#include "ss_crc8.h"

#define SS_CRC8_POLY 0x1Du

static uint8_t crc8_update(uint8_t crc, const uint8_t *data, size_t len)
{
    uint32_t c = crc;
    for (size_t i = 0; i < len; i++) {
        c ^= data[i];
        for (unsigned bit = 0; bit < 8u; bit++) {
            c = (c & 0x80u) ? ((c << 1) ^ SS_CRC8_POLY) : (c << 1);
        }
        c &= 0xFFu;
    }
    return (uint8_t)c;
}

uint8_t ss_crc8_sae_j1850(const uint8_t *data, size_t len)
{
    return (uint8_t)(crc8_update(0xFFu, data, len) ^ 0xFFu);
}

uint8_t ss_frame_check_value(uint32_t frame_id, const uint8_t data[8])
{
    const uint8_t id_le[2] = {(uint8_t)(frame_id & 0xFFu), (uint8_t)((frame_id >> 8) & 0xFFu)};
    uint8_t crc = crc8_update(0xFFu, id_le, sizeof id_le);
    crc = crc8_update(crc, data, 7u);
    return (uint8_t)(crc ^ 0xFFu);
}
