/* SPSC edge ring: order, full ring (drop + count), index wrap. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "ss_ring.h"

static void test_fifo_order(void **state)
{
    (void)state;
    ss_ring_t r;
    ss_ring_init(&r);
    ss_edge_t e;
    assert_false(ss_ring_pop(&r, &e));
    assert_true(ss_ring_push(&r, 10, true));
    assert_true(ss_ring_push(&r, 20, false));
    assert_int_equal(ss_ring_count(&r), 2);
    assert_true(ss_ring_pop(&r, &e));
    assert_int_equal(e.t_us, 10);
    assert_int_equal(e.closed, 1);
    assert_true(ss_ring_pop(&r, &e));
    assert_int_equal(e.t_us, 20);
    assert_int_equal(e.closed, 0);
    assert_false(ss_ring_pop(&r, &e));
    assert_int_equal(ss_ring_count(&r), 0);
}

static void test_full_drops_and_counts(void **state)
{
    (void)state;
    ss_ring_t r;
    ss_ring_init(&r);
    for (uint32_t i = 0; i < SS_RING_SIZE; i++) {
        assert_true(ss_ring_push(&r, i, (i & 1u) != 0u));
    }
    assert_false(ss_ring_push(&r, 999, true));
    assert_false(ss_ring_push(&r, 1000, true));
    assert_int_equal(ss_ring_overflows(&r), 2);
    assert_int_equal(ss_ring_count(&r), SS_RING_SIZE);
    ss_edge_t e;
    for (uint32_t i = 0; i < SS_RING_SIZE; i++) { /* the queued edges are intact */
        assert_true(ss_ring_pop(&r, &e));
        assert_int_equal(e.t_us, i);
    }
    assert_false(ss_ring_pop(&r, &e));
    assert_true(ss_ring_push(&r, 5, true)); /* room again */
}

static void test_index_wrap(void **state)
{
    (void)state;
    ss_ring_t r;
    ss_ring_init(&r);
    r.idx.head = r.idx.tail = UINT32_MAX - 2u; /* free-running indices about to wrap */
    for (uint32_t i = 0; i < SS_RING_SIZE; i++) {
        assert_true(ss_ring_push(&r, 100 + i, true));
    }
    assert_false(ss_ring_push(&r, 0, true));
    assert_int_equal(ss_ring_count(&r), SS_RING_SIZE);
    ss_edge_t e;
    for (uint32_t i = 0; i < SS_RING_SIZE; i++) {
        assert_true(ss_ring_pop(&r, &e));
        assert_int_equal(e.t_us, 100 + i);
    }
    assert_int_equal(ss_ring_count(&r), 0);
    assert_true(r.idx.head < 100u); /* it did wrap */
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_fifo_order),
        cmocka_unit_test(test_full_drops_and_counts),
        cmocka_unit_test(test_index_wrap),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
