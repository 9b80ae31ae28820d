/* Stride state machine: hand-computed T_f/T_s, debounce, missing edges, stuck switch, timer wrap. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include "ss_contact.h"

#define DEBOUNCE 5000u
#define STUCK    2000000u

static ss_contact_t c;
static ss_stride_t s;

static int setup(void **state)
{
    (void)state;
    ss_contact_init(&c, DEBOUNCE, STUCK);
    return 0;
}

static ss_contact_event_t edge(uint32_t t, int closed)
{
    return ss_contact_on_edge(&c, t, closed != 0, &s);
}

static void test_normal_strides(void **state)
{
    (void)state;
    assert_int_equal(edge(1000, 0), SS_CONTACT_LIFTOFF); /* boot in flight: no stride yet */
    assert_int_equal(edge(401000, 1), SS_CONTACT_TOUCHDOWN);
    assert_int_equal(edge(601000, 0), SS_CONTACT_STRIDE);
    assert_int_equal(s.t_flight_us, 400000); /* 401000 - 1000 */
    assert_int_equal(s.t_stance_us, 200000); /* 601000 - 401000 */
    assert_int_equal(s.t_td_us, 401000);
    assert_int_equal(s.t_lo_us, 601000);
    assert_int_equal(s.index, 0);
    assert_int_equal(s.flags, 0);
    assert_int_equal(edge(1001000, 1), SS_CONTACT_TOUCHDOWN);
    assert_int_equal(edge(1151000, 0), SS_CONTACT_STRIDE);
    assert_int_equal(s.t_flight_us, 400000); /* 1001000 - 601000 */
    assert_int_equal(s.t_stance_us, 150000);
    assert_int_equal(s.index, 1);
    assert_int_equal(s.flags, 0);
    assert_int_equal(c.debounce_rejects + c.missing_edges + c.stuck_events, 0);
}

static void test_boot_in_stance_waits_for_full_stride(void **state)
{
    (void)state;
    assert_int_equal(edge(0, 1), SS_CONTACT_TOUCHDOWN);
    assert_int_equal(edge(200000, 0), SS_CONTACT_LIFTOFF); /* flight before it unknown */
    assert_int_equal(edge(600000, 1), SS_CONTACT_TOUCHDOWN);
    assert_int_equal(edge(800000, 0), SS_CONTACT_STRIDE);
    assert_int_equal(s.t_flight_us, 400000);
    assert_int_equal(s.index, 1);
}

static void test_bounce_at_touchdown(void **state)
{
    (void)state;
    edge(1000, 0);
    assert_int_equal(edge(401000, 1), SS_CONTACT_TOUCHDOWN);
    assert_int_equal(edge(401300, 0), SS_CONTACT_NONE); /* stance of 300 us: bounce */
    assert_int_equal(edge(401600, 1), SS_CONTACT_NONE); /* its partner */
    assert_int_equal(edge(601000, 0), SS_CONTACT_STRIDE);
    assert_int_equal(s.t_flight_us, 400000); /* the first contact counts */
    assert_int_equal(s.t_stance_us, 200000);
    assert_int_equal(s.flags, SS_STRIDE_DEBOUNCE);
    assert_int_equal(c.debounce_rejects, 1);
    edge(1001000, 1);
    assert_int_equal(edge(1201000, 0), SS_CONTACT_STRIDE);
    assert_int_equal(s.flags, 0); /* flags belong to one stride */
}

static void test_bounce_at_liftoff_flags_next_stride(void **state)
{
    (void)state;
    edge(1000, 0);
    edge(401000, 1);
    assert_int_equal(edge(601000, 0), SS_CONTACT_STRIDE);
    assert_int_equal(edge(601200, 1), SS_CONTACT_NONE);
    assert_int_equal(edge(601500, 0), SS_CONTACT_NONE);
    assert_int_equal(edge(1001000, 1), SS_CONTACT_TOUCHDOWN);
    assert_int_equal(edge(1201000, 0), SS_CONTACT_STRIDE);
    assert_int_equal(s.t_flight_us, 400000); /* from the first liftoff, not the bounce */
    assert_int_equal(s.t_stance_us, 200000);
    assert_int_equal(s.flags, SS_STRIDE_DEBOUNCE);
}

static void test_repeated_bounces(void **state)
{
    (void)state;
    edge(1000, 0);
    edge(401000, 1);
    for (uint32_t k = 1; k <= 3; k++) { /* three bounce pairs inside the debounce window */
        assert_int_equal(edge(401000 + 1000 * k, 0), SS_CONTACT_NONE);
        assert_int_equal(edge(401000 + 1000 * k + 200, 1), SS_CONTACT_NONE);
    }
    assert_int_equal(c.debounce_rejects, 3);
    assert_int_equal(edge(601000, 0), SS_CONTACT_STRIDE);
    assert_int_equal(s.t_stance_us, 200000);
}

static void test_missing_touchdown(void **state)
{
    (void)state;
    edge(1000, 0);
    edge(401000, 1);
    assert_int_equal(edge(601000, 0), SS_CONTACT_STRIDE);
    /* touchdown at 1001000 lost: a second open */
    assert_int_equal(edge(1201000, 0), SS_CONTACT_LIFTOFF);
    assert_int_equal(c.missing_edges, 1);
    assert_int_equal(edge(1601000, 1), SS_CONTACT_TOUCHDOWN);
    assert_int_equal(edge(1801000, 0), SS_CONTACT_STRIDE);
    assert_int_equal(s.t_flight_us, 400000); /* measured from the resynchronising liftoff */
    assert_int_equal(s.t_stance_us, 200000);
    assert_int_equal(s.flags, SS_STRIDE_MISSING);
}

static void test_missing_liftoff(void **state)
{
    (void)state;
    edge(1000, 0);
    edge(401000, 1);
    /* liftoff at 601000 lost: a second close */
    assert_int_equal(edge(1001000, 1), SS_CONTACT_TOUCHDOWN);
    assert_int_equal(c.missing_edges, 1);
    assert_int_equal(edge(1201000, 0), SS_CONTACT_LIFTOFF); /* its flight is unknown */
    edge(1601000, 1);
    assert_int_equal(edge(1801000, 0), SS_CONTACT_STRIDE);
    assert_int_equal(s.t_flight_us, 400000);
    assert_int_equal(s.flags, SS_STRIDE_MISSING);
}

static void test_bounce_partner_never_comes(void **state)
{
    (void)state;
    edge(1000, 0);
    edge(401000, 1);
    assert_int_equal(edge(402000, 0), SS_CONTACT_NONE); /* rejected as a bounce */
    /* the switch stays open; the next edge is a late close: treated as a missing edge */
    assert_int_equal(edge(802000, 1), SS_CONTACT_TOUCHDOWN);
    assert_int_equal(c.missing_edges, 1);
    assert_int_equal(c.debounce_rejects, 1);
}

static void test_stuck_in_flight_by_poll(void **state)
{
    (void)state;
    edge(1000, 0);
    ss_contact_poll(&c, 1000 + STUCK); /* exactly the timeout: not yet */
    assert_false(ss_contact_is_stuck(&c));
    ss_contact_poll(&c, 1000 + STUCK + 1u);
    assert_true(ss_contact_is_stuck(&c));
    ss_contact_poll(&c, 1000 + 2u * STUCK);
    assert_int_equal(c.stuck_events, 1); /* once per gap */
    assert_int_equal(edge(5000000, 1), SS_CONTACT_TOUCHDOWN);
    assert_false(ss_contact_is_stuck(&c));
    assert_int_equal(edge(5200000, 0), SS_CONTACT_LIFTOFF); /* the long flight is not reported */
    edge(5600000, 1);
    assert_int_equal(edge(5800000, 0), SS_CONTACT_STRIDE);
    assert_int_equal(s.t_flight_us, 400000);
    assert_int_equal(s.flags, SS_STRIDE_STUCK);
}

static void test_stuck_in_stance_by_late_edge(void **state)
{
    (void)state;
    edge(1000, 0);
    edge(401000, 1);
    /* no poll at all: the liftoff itself shows the stance lasted beyond the timeout */
    assert_int_equal(edge(401000 + STUCK + 10u, 0), SS_CONTACT_LIFTOFF);
    assert_int_equal(c.stuck_events, 1);
    assert_false(ss_contact_is_stuck(&c));
}

static void test_poll_behind_last_edge_is_ignored(void **state)
{
    (void)state;
    edge(5000000, 0);
    ss_contact_poll(&c, 4000000); /* a clock behind the edge: not a 71-minute gap */
    assert_false(ss_contact_is_stuck(&c));
    assert_int_equal(c.stuck_events, 0);
}

static void test_timer_wraps_mid_stride(void **state)
{
    (void)state;
    const uint32_t lo = UINT32_MAX - 99999u; /* 100000 us before the wrap */
    edge(lo, 0);
    assert_int_equal(edge(lo + 400000u, 1), SS_CONTACT_TOUCHDOWN); /* 300000 after it */
    assert_int_equal(edge(lo + 600000u, 0), SS_CONTACT_STRIDE);
    assert_int_equal(s.t_td_us, 300000);
    assert_int_equal(s.t_flight_us, 400000);
    assert_int_equal(s.t_stance_us, 200000);
    assert_int_equal(s.flags, SS_STRIDE_WRAPPED);
    assert_int_equal(c.stuck_events, 0);
}

static void test_wrap_inside_stance(void **state)
{
    (void)state;
    edge(UINT32_MAX - 500000u, 0);
    edge(UINT32_MAX - 100000u, 1);
    assert_int_equal(edge(99999u, 0), SS_CONTACT_STRIDE); /* 200000 us later, across 0 */
    assert_int_equal(s.t_stance_us, 200000);
    assert_int_equal(s.flags, SS_STRIDE_WRAPPED);
}

static void test_resync_after_lost_edges(void **state)
{
    (void)state;
    edge(1000, 0);
    edge(401000, 1);
    ss_contact_resync(&c, 3);
    assert_int_equal(c.missing_edges, 3);
    assert_int_equal(edge(601000, 0), SS_CONTACT_LIFTOFF); /* not paired across the loss */
    edge(1001000, 1);
    assert_int_equal(edge(1201000, 0), SS_CONTACT_STRIDE);
    assert_int_equal(s.flags, SS_STRIDE_MISSING);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test_setup(test_normal_strides, setup),
        cmocka_unit_test_setup(test_boot_in_stance_waits_for_full_stride, setup),
        cmocka_unit_test_setup(test_bounce_at_touchdown, setup),
        cmocka_unit_test_setup(test_bounce_at_liftoff_flags_next_stride, setup),
        cmocka_unit_test_setup(test_repeated_bounces, setup),
        cmocka_unit_test_setup(test_missing_touchdown, setup),
        cmocka_unit_test_setup(test_missing_liftoff, setup),
        cmocka_unit_test_setup(test_bounce_partner_never_comes, setup),
        cmocka_unit_test_setup(test_stuck_in_flight_by_poll, setup),
        cmocka_unit_test_setup(test_stuck_in_stance_by_late_edge, setup),
        cmocka_unit_test_setup(test_poll_behind_last_edge_is_ignored, setup),
        cmocka_unit_test_setup(test_timer_wraps_mid_stride, setup),
        cmocka_unit_test_setup(test_wrap_inside_stance, setup),
        cmocka_unit_test_setup(test_resync_after_lost_edges, setup),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
