/* CRC-8/SAE-J1850 and the frame check value against the values the DBC and host/protocol.py
 * define (check string, hand-computed frame). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "ss_crc8.h"

static void test_check_string(void **state)
{
    (void)state;
    const uint8_t check[] = "123456789";
    assert_int_equal(ss_crc8_sae_j1850(check, 9), 0x4B);
}

static void test_empty_is_init_xor_out(void **state)
{
    (void)state;
    /* no data: 0xFF ^ 0xFF */
    assert_int_equal(ss_crc8_sae_j1850(NULL, 0), 0x00);
}

static void test_single_zero_byte(void **state)
{
    (void)state;
    /* 0xFF shifted through poly 0x1D eight times is 0xC4; xorout gives 0x3B */
    const uint8_t zero = 0;
    assert_int_equal(ss_crc8_sae_j1850(&zero, 1), 0x3B);
}

static void test_frame_check_covers_id_and_seven_bytes(void **state)
{
    (void)state;
    const uint8_t data[8] = {1, 2, 3, 4, 5, 6, 7, 0xAA};
    const uint8_t manual[9] = {0x00, 0x01, 1, 2, 3, 4, 5, 6, 7}; /* id 0x100 little endian */
    assert_int_equal(ss_frame_check_value(0x100, data), ss_crc8_sae_j1850(manual, 9));
    uint8_t other[8] = {1, 2, 3, 4, 5, 6, 7, 0x55}; /* byte 7 (the Crc itself) is not covered */
    assert_int_equal(ss_frame_check_value(0x100, other), ss_frame_check_value(0x100, data));
    other[6] = 8;
    assert_int_not_equal(ss_frame_check_value(0x100, other), ss_frame_check_value(0x100, data));
    assert_int_not_equal(ss_frame_check_value(0x101, data), ss_frame_check_value(0x100, data));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_check_string),
        cmocka_unit_test(test_empty_is_init_xor_out),
        cmocka_unit_test(test_single_zero_byte),
        cmocka_unit_test(test_frame_check_covers_id_and_seven_bytes),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
