/* The udp_multicast wire codec against bytes python-can's pack_message() wrote (msgpack 1.x,
 * python-can 4.x), and the decoder against damaged datagrams. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#include "can_msgpack.h"

/* pack_message(Message(timestamp=1.5, arbitration_id=0x180, data=01 02 03 04 05 06 07 ff,
 * is_extended_id=False, channel=None)) */
static const uint8_t PY_A[] = {
    0x8b, 0xa9, 0x74, 0x69, 0x6d, 0x65, 0x73, 0x74, 0x61, 0x6d, 0x70, 0xcb, 0x3f, 0xf8, 0x00,
    0x00, 0x00, 0x00, 0x00, 0x00, 0xae, 0x61, 0x72, 0x62, 0x69, 0x74, 0x72, 0x61, 0x74, 0x69,
    0x6f, 0x6e, 0x5f, 0x69, 0x64, 0xcd, 0x01, 0x80, 0xae, 0x69, 0x73, 0x5f, 0x65, 0x78, 0x74,
    0x65, 0x6e, 0x64, 0x65, 0x64, 0x5f, 0x69, 0x64, 0xc2, 0xaf, 0x69, 0x73, 0x5f, 0x72, 0x65,
    0x6d, 0x6f, 0x74, 0x65, 0x5f, 0x66, 0x72, 0x61, 0x6d, 0x65, 0xc2, 0xae, 0x69, 0x73, 0x5f,
    0x65, 0x72, 0x72, 0x6f, 0x72, 0x5f, 0x66, 0x72, 0x61, 0x6d, 0x65, 0xc2, 0xa7, 0x63, 0x68,
    0x61, 0x6e, 0x6e, 0x65, 0x6c, 0xc0, 0xa3, 0x64, 0x6c, 0x63, 0x08, 0xa4, 0x64, 0x61, 0x74,
    0x61, 0xc4, 0x08, 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07, 0xff, 0xa5, 0x69, 0x73, 0x5f,
    0x66, 0x64, 0xc2, 0xae, 0x62, 0x69, 0x74, 0x72, 0x61, 0x74, 0x65, 0x5f, 0x73, 0x77, 0x69,
    0x74, 0x63, 0x68, 0xc2, 0xb5, 0x65, 0x72, 0x72, 0x6f, 0x72, 0x5f, 0x73, 0x74, 0x61, 0x74,
    0x65, 0x5f, 0x69, 0x6e, 0x64, 0x69, 0x63, 0x61, 0x74, 0x6f, 0x72, 0xc2};

/* pack_message(Message(timestamp=0.0, arbitration_id=0x7f, data=b"", channel="vcan0")) */
static const uint8_t PY_B[] = {
    0x8b, 0xa9, 0x74, 0x69, 0x6d, 0x65, 0x73, 0x74, 0x61, 0x6d, 0x70, 0xcb, 0x00, 0x00, 0x00, 0x00,
    0x00, 0x00, 0x00, 0x00, 0xae, 0x61, 0x72, 0x62, 0x69, 0x74, 0x72, 0x61, 0x74, 0x69, 0x6f, 0x6e,
    0x5f, 0x69, 0x64, 0x7f, 0xae, 0x69, 0x73, 0x5f, 0x65, 0x78, 0x74, 0x65, 0x6e, 0x64, 0x65, 0x64,
    0x5f, 0x69, 0x64, 0xc2, 0xaf, 0x69, 0x73, 0x5f, 0x72, 0x65, 0x6d, 0x6f, 0x74, 0x65, 0x5f, 0x66,
    0x72, 0x61, 0x6d, 0x65, 0xc2, 0xae, 0x69, 0x73, 0x5f, 0x65, 0x72, 0x72, 0x6f, 0x72, 0x5f, 0x66,
    0x72, 0x61, 0x6d, 0x65, 0xc2, 0xa7, 0x63, 0x68, 0x61, 0x6e, 0x6e, 0x65, 0x6c, 0xa5, 0x76, 0x63,
    0x61, 0x6e, 0x30, 0xa3, 0x64, 0x6c, 0x63, 0x00, 0xa4, 0x64, 0x61, 0x74, 0x61, 0xc4, 0x00, 0xa5,
    0x69, 0x73, 0x5f, 0x66, 0x64, 0xc2, 0xae, 0x62, 0x69, 0x74, 0x72, 0x61, 0x74, 0x65, 0x5f, 0x73,
    0x77, 0x69, 0x74, 0x63, 0x68, 0xc2, 0xb5, 0x65, 0x72, 0x72, 0x6f, 0x72, 0x5f, 0x73, 0x74, 0x61,
    0x74, 0x65, 0x5f, 0x69, 0x6e, 0x64, 0x69, 0x63, 0x61, 0x74, 0x6f, 0x72, 0xc2};

/* Offset of the is_extended_id value byte (0xc2) in PY_A. */
#define PY_A_EXTENDED_AT 53u

static void pack_matches_python(void **state)
{
    (void)state;
    ss_can_frame_t f = {0x180u, 8u, {1, 2, 3, 4, 5, 6, 7, 0xff}};
    uint8_t buf[SS_MP_MAX_PACKED];
    size_t n = ss_mp_pack_frame(&f, 1.5, buf, sizeof buf);
    assert_int_equal(n, sizeof PY_A);
    assert_memory_equal(buf, PY_A, sizeof PY_A);
}

static void pack_rejects_small_buffer_and_bad_frames(void **state)
{
    (void)state;
    ss_can_frame_t f = {0x180u, 8u, {0}};
    uint8_t buf[SS_MP_MAX_PACKED];
    assert_int_equal(ss_mp_pack_frame(&f, 0.0, buf, sizeof PY_A - 1u), 0);
    f.len = 9u;
    assert_int_equal(ss_mp_pack_frame(&f, 0.0, buf, sizeof buf), 0);
    f.len = 8u;
    f.id = 0x800u;
    assert_int_equal(ss_mp_pack_frame(&f, 0.0, buf, sizeof buf), 0);
}

static void unpack_python_frames(void **state)
{
    (void)state;
    ss_can_frame_t f;
    memset(&f, 0xAA, sizeof f);
    assert_int_equal(ss_mp_unpack_frame(PY_A, sizeof PY_A, &f), SS_MP_OK);
    assert_int_equal(f.id, 0x180u);
    assert_int_equal(f.len, 8u);
    static const uint8_t want[8] = {1, 2, 3, 4, 5, 6, 7, 0xff};
    assert_memory_equal(f.data, want, 8);
    assert_int_equal(ss_mp_unpack_frame(PY_B, sizeof PY_B, &f), SS_MP_OK);
    assert_int_equal(f.id, 0x7fu);
    assert_int_equal(f.len, 0u);
}

static void unpack_skips_non_classic(void **state)
{
    (void)state;
    uint8_t buf[sizeof PY_A];
    memcpy(buf, PY_A, sizeof buf);
    assert_int_equal(buf[PY_A_EXTENDED_AT], 0xc2);
    buf[PY_A_EXTENDED_AT] = 0xc3; /* is_extended_id = True */
    ss_can_frame_t f;
    assert_int_equal(ss_mp_unpack_frame(buf, sizeof buf, &f), SS_MP_NOT_CLASSIC);
}

static void unpack_rejects_every_truncation(void **state)
{
    (void)state;
    ss_can_frame_t f;
    for (size_t n = 0; n < sizeof PY_A; n++) {
        assert_int_equal(ss_mp_unpack_frame(PY_A, n, &f), SS_MP_MALFORMED);
    }
    uint8_t longer[sizeof PY_A + 1u];
    memcpy(longer, PY_A, sizeof PY_A);
    longer[sizeof PY_A] = 0xc0; /* trailing byte */
    assert_int_equal(ss_mp_unpack_frame(longer, sizeof longer, &f), SS_MP_MALFORMED);
}

static void unpack_rejects_dlc_mismatch_and_bad_types(void **state)
{
    (void)state;
    ss_can_frame_t f;
    uint8_t buf[sizeof PY_A];
    memcpy(buf, PY_A, sizeof buf);
    buf[100] = 0x07; /* "dlc": 8 -> 7, data still 8 bytes */
    assert_int_equal(PY_A[100], 0x08);
    assert_int_equal(ss_mp_unpack_frame(buf, sizeof buf, &f), SS_MP_MALFORMED);
    memcpy(buf, PY_A, sizeof buf);
    buf[0] = 0x93; /* an array, not a map */
    assert_int_equal(ss_mp_unpack_frame(buf, sizeof buf, &f), SS_MP_MALFORMED);
}

static void unpack_keys_in_any_order_and_nested_unknown(void **state)
{
    (void)state;
    /* {"x": [1, {"y": nil}], "data": b"\x05", "arbitration_id": 0x100} */
    static const uint8_t buf[] = {0x83, 0xa1, 'x', 0x92, 0x01, 0x81, 0xa1, 'y',  0xc0,
                                  0xa4, 'd',  'a', 't',  'a',  0xc4, 0x01, 0x05, 0xae,
                                  'a',  'r',  'b', 'i',  't',  'r',  'a',  't',  'i',
                                  'o',  'n',  '_', 'i',  'd',  0xcd, 0x01, 0x00};
    ss_can_frame_t f;
    assert_int_equal(ss_mp_unpack_frame(buf, sizeof buf, &f), SS_MP_OK);
    assert_int_equal(f.id, 0x100u);
    assert_int_equal(f.len, 1u);
    assert_int_equal(f.data[0], 5u);
}

static void unpack_survives_random_bytes(void **state)
{
    (void)state;
    uint32_t lcg = 12345u;
    uint8_t buf[200];
    ss_can_frame_t f;
    for (int round = 0; round < 20000; round++) {
        memcpy(buf, PY_A, sizeof PY_A);
        for (int k = 0; k < 4; k++) { /* flip a few bytes of a valid datagram */
            lcg = lcg * 1664525u + 1013904223u;
            buf[(lcg >> 8) % sizeof PY_A] = (uint8_t)(lcg >> 24);
        }
        ss_mp_result_t r = ss_mp_unpack_frame(buf, sizeof PY_A, &f);
        assert_true(r == SS_MP_OK || r == SS_MP_MALFORMED || r == SS_MP_NOT_CLASSIC);
        if (r == SS_MP_OK) {
            assert_true(f.len <= 8u && f.id <= 0x7FFu);
        }
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(pack_matches_python),
        cmocka_unit_test(pack_rejects_small_buffer_and_bad_frames),
        cmocka_unit_test(unpack_python_frames),
        cmocka_unit_test(unpack_skips_non_classic),
        cmocka_unit_test(unpack_rejects_every_truncation),
        cmocka_unit_test(unpack_rejects_dlc_mismatch_and_bad_types),
        cmocka_unit_test(unpack_keys_in_any_order_and_nested_unknown),
        cmocka_unit_test(unpack_survives_random_bytes),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
