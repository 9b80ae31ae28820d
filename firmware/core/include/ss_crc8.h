/* CRC-8/SAE-J1850 and the slipsense frame check value (host/protocol/slipsense.dbc, top comment). */
#ifndef SS_CRC8_H
#define SS_CRC8_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* CRC-8/SAE-J1850: poly 0x1D, init 0xFF, xorout 0xFF, not reflected; "123456789" -> 0x4B.
 * data may be NULL only when len is 0. */
uint8_t ss_crc8_sae_j1850(const uint8_t *data, size_t len);

/* Check value of a checked frame (Crc signal, byte 7): the CRC over the 11-bit identifier as two
 * little-endian bytes followed by data bytes 0..6. Same as host.protocol.frame_check_value. */
uint8_t ss_frame_check_value(uint32_t frame_id, const uint8_t data[8]);

#ifdef __cplusplus
}
#endif

#endif /* SS_CRC8_H */
