/* python-can's udp_multicast wire format: one msgpack map per CAN frame.
 *
 * The map is the one can/interfaces/udp_multicast/utils.py pack_message() writes:
 *   {"timestamp": float64, "arbitration_id": int, "is_extended_id": bool,
 *    "is_remote_frame": bool, "is_error_frame": bool, "channel": nil|str|int, "dlc": int,
 *    "data": bin, "is_fd": bool, "bitrate_switch": bool, "error_state_indicator": bool}
 * Only this map is supported; it is not a general msgpack library. The decoder treats its input as
 * untrusted network data: every read is bounds-checked and nesting is limited.
 */
#ifndef SS_CAN_MSGPACK_H
#define SS_CAN_MSGPACK_H

#include <stddef.h>
#include <stdint.h>

#include "ss_can.h"

/* Largest datagram ss_mp_pack_frame() writes (11 keys, 8 data bytes) is 162 bytes; with margin. */
#define SS_MP_MAX_PACKED 256u

typedef enum {
    SS_MP_OK = 0,
    SS_MP_MALFORMED = -1,   /* not a msgpack map of the expected shape (truncated, bad types) */
    SS_MP_NOT_CLASSIC = -2, /* a valid frame the node does not take: extended, remote, error, FD */
} ss_mp_result_t;

/* Pack a classic CAN data frame (11-bit id, len <= 8) with a send timestamp (Unix seconds).
 * Returns the number of bytes written to buf, or 0 when cap is too small or the frame invalid. */
size_t ss_mp_pack_frame(const ss_can_frame_t *frame, double timestamp, uint8_t *buf, size_t cap);

/* Unpack one datagram into frame. Keys may come in any order; unknown keys are skipped. */
ss_mp_result_t ss_mp_unpack_frame(const uint8_t *buf, size_t len, ss_can_frame_t *frame);

#endif
