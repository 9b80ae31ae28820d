/* SPSC ring indices: empty, full, slot order, and the free-running indices across 2^32. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "ss_spsc.h"

#define SIZE 4u

static void test_empty(void **state)
{
    (void)state;
    ss_spsc_t q;
    uint32_t slot = 77u;
    ss_spsc_init(&q);
    assert_int_equal(ss_spsc_count(&q), 0u);
    assert_false(ss_spsc_peek(&q, SIZE, &slot));
    assert_int_equal(slot, 77u); /* untouched */
}

static void test_reserve_is_invisible_until_published(void **state)
{
    (void)state;
    ss_spsc_t q;
    uint32_t w, r;
    ss_spsc_init(&q);
    assert_true(ss_spsc_reserve(&q, SIZE, &w));
    assert_int_equal(w, 0u);
    assert_false(ss_spsc_peek(&q, SIZE, &r));
    ss_spsc_publish(&q);
    assert_int_equal(ss_spsc_count(&q), 1u);
    assert_true(ss_spsc_peek(&q, SIZE, &r));
    assert_int_equal(r, 0u);
    assert_true(ss_spsc_peek(&q, SIZE, &r)); /* peeking again is the same slot */
    assert_int_equal(r, 0u);
    ss_spsc_release(&q);
    assert_int_equal(ss_spsc_count(&q), 0u);
    assert_false(ss_spsc_peek(&q, SIZE, &r));
}

static void test_full_uses_every_slot(void **state)
{
    (void)state;
    ss_spsc_t q;
    uint32_t slot = 0u;
    ss_spsc_init(&q);
    for (uint32_t i = 0; i < SIZE; i++) {
        assert_true(ss_spsc_reserve(&q, SIZE, &slot));
        assert_int_equal(slot, i);
        ss_spsc_publish(&q);
    }
    assert_int_equal(ss_spsc_count(&q), SIZE);
    slot = 77u;
    assert_false(ss_spsc_reserve(&q, SIZE, &slot));
    assert_int_equal(slot, 77u); /* untouched */
    assert_true(ss_spsc_peek(&q, SIZE, &slot));
    ss_spsc_release(&q);
    assert_true(ss_spsc_reserve(&q, SIZE, &slot)); /* one slot free again: the oldest */
    assert_int_equal(slot, 0u);
}

static void test_indices_wrap_at_2_pow_32(void **state)
{
    (void)state;
    ss_spsc_t q;
    uint32_t slot;
    q.head = q.tail = UINT32_MAX - 1u; /* slot 2 of 4; two pushes from the wrap */
    for (uint32_t i = 0; i < SIZE; i++) {
        assert_true(ss_spsc_reserve(&q, SIZE, &slot));
        assert_int_equal(slot, (2u + i) % SIZE);
        ss_spsc_publish(&q);
    }
    assert_int_equal(q.head, 2u); /* wrapped */
    assert_int_equal(ss_spsc_count(&q), SIZE);
    assert_false(ss_spsc_reserve(&q, SIZE, &slot)); /* full although head < tail */
    for (uint32_t i = 0; i < SIZE; i++) {
        assert_true(ss_spsc_peek(&q, SIZE, &slot));
        assert_int_equal(slot, (2u + i) % SIZE);
        ss_spsc_release(&q);
    }
    assert_int_equal(q.tail, 2u);
    assert_int_equal(ss_spsc_count(&q), 0u);
    assert_false(ss_spsc_peek(&q, SIZE, &slot));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_empty),
        cmocka_unit_test(test_reserve_is_invisible_until_published),
        cmocka_unit_test(test_full_uses_every_slot),
        cmocka_unit_test(test_indices_wrap_at_2_pow_32),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
