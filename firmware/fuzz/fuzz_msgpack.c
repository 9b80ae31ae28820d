/* Harness (4): the POSIX node's decoder of python-can udp_multicast datagrams
 * (firmware/port/posix/can_msgpack.c), on arbitrary bytes: the decoder reads network data.
 *
 * Checks: the result is one of SS_MP_OK / MALFORMED / NOT_CLASSIC; a refused datagram leaves
 * the frame untouched; a decoded frame is a classic one (id <= 0x7FF, len <= 8, the bytes past
 * len zero) and survives a round trip: ss_mp_pack_frame writes it (at most SS_MP_MAX_PACKED
 * bytes) and ss_mp_unpack_frame reads back the same frame. */
#include <string.h>

#include "can_msgpack.h"
#include "fuzz_util.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    ss_can_frame_t f, sentinel;
    memset(&sentinel, 0xA5, sizeof sentinel);
    memcpy(&f, &sentinel, sizeof f);
    const ss_mp_result_t r = ss_mp_unpack_frame(data, size, &f);
    SS_FUZZ_CHECK(r == SS_MP_OK || r == SS_MP_MALFORMED || r == SS_MP_NOT_CLASSIC, "result %d",
                  (int)r);
    if (r != SS_MP_OK) {
        SS_FUZZ_CHECK(memcmp(&f, &sentinel, sizeof f) == 0, "a refused datagram wrote the frame");
        return 0;
    }
    SS_FUZZ_CHECK(f.id <= 0x7FFu && f.len <= 8u, "id 0x%x len %u", (unsigned)f.id, f.len);
    for (unsigned k = f.len; k < 8u; k++) {
        SS_FUZZ_CHECK(f.data[k] == 0u, "data[%u] = 0x%x past len %u", k, f.data[k], f.len);
    }
    uint8_t buf[SS_MP_MAX_PACKED];
    const size_t n = ss_mp_pack_frame(&f, 1.5, buf, sizeof buf);
    SS_FUZZ_CHECK(n > 0u && n <= sizeof buf, "pack of a decoded frame: %zu bytes", n);
    ss_can_frame_t back;
    memcpy(&back, &sentinel, sizeof back);
    SS_FUZZ_CHECK(ss_mp_unpack_frame(buf, n, &back) == SS_MP_OK, "round trip refused");
    SS_FUZZ_CHECK(back.id == f.id && back.len == f.len &&
                      memcmp(back.data, f.data, sizeof f.data) == 0,
                  "round trip changed the frame");
    return 0;
}
