/* The two-window check (ss_innovation.h): the fixed limit of a model without a floor at every
 * int32 edge, and the learned limit by hand: its start, each update, the floor and the ceiling,
 * the clip of a large |d|, the flag decided before the update, truncation toward zero. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>
#include <cmocka.h>

#include "ss_innovation.h"
#include "ss_mlp.h"

/* Only the two-window fields matter here: the network is never run. */
static ss_model_t model_fixed(int32_t limit)
{
    ss_model_t m;
    memset(&m, 0, sizeof m);
    m.innovation_limit_raw = limit;
    return m;
}

static ss_model_t model_learning(int32_t limit, int32_t floor_raw, uint16_t gain_q8, uint8_t shift)
{
    ss_model_t m = model_fixed(limit);
    m.innovation_floor_raw = floor_raw;
    m.innovation_gain_q8 = gain_q8;
    m.innovation_rate_shift = shift;
    return m;
}

/* One pair at |d| = mag (y_prev_next 10000, y above it). */
static uint8_t step_mag(ss_innovation_t *t, const ss_model_t *m, int32_t mag)
{
    return ss_innovation_step(t, m, 10000, 10000 + mag, true, 0);
}

/* Without a floor: |y - y_prev_next| > limit, exact at the limit, both signs, every int32 pair;
 * nothing is learned. */
static void test_fixed_limit(void **state)
{
    (void)state;
    ss_model_t m = model_fixed(0);
    ss_innovation_t t;
    ss_innovation_init(&t, &m);
    assert_int_equal(t.mean_q4, 0);
    /* limit 0: never */
    assert_int_equal(ss_innovation_limit(&t, &m), 0);
    assert_int_equal(ss_innovation_step(&t, &m, 10000, 10000, true, 0), 0);
    assert_int_equal(ss_innovation_step(&t, &m, 0, 65535, true, 0), 0);
    assert_int_equal(ss_innovation_step(&t, &m, INT32_MIN, INT32_MAX, true, 0), 0);
    assert_int_equal(ss_innovation_step(&t, NULL, 0, 65535, true, 0), 0);

    m.innovation_limit_raw = 50;
    ss_innovation_init(&t, &m);
    assert_int_equal(t.mean_q4, 0);
    assert_int_equal(ss_innovation_limit(&t, &m), 50);
    assert_int_equal(ss_innovation_step(&t, &m, 10000, 10000, true, 0), 0);
    assert_int_equal(ss_innovation_step(&t, &m, 10000, 10050, true, 0), 0);
    assert_int_equal(ss_innovation_step(&t, &m, 10000, 9950, true, 0), 0);
    assert_int_equal(ss_innovation_step(&t, &m, 10000, 10051, true, 0), SS_MLP_STATUS_INCONSISTENT);
    assert_int_equal(ss_innovation_step(&t, &m, 10000, 9949, true, 0), SS_MLP_STATUS_INCONSISTENT);
    assert_int_equal(ss_innovation_step(&t, &m, 0, 65535, true, 0), SS_MLP_STATUS_INCONSISTENT);
    assert_int_equal(ss_innovation_step(&t, &m, 65535, 0, true, 0), SS_MLP_STATUS_INCONSISTENT);
    /* the difference of any two int32 does not wrap (UBSan watches) */
    assert_int_equal(ss_innovation_step(&t, &m, INT32_MIN, INT32_MAX, true, 0),
                     SS_MLP_STATUS_INCONSISTENT);
    assert_int_equal(ss_innovation_step(&t, &m, INT32_MAX, INT32_MIN, true, 0),
                     SS_MLP_STATUS_INCONSISTENT);
    /* a flagged or clean pair leaves the limit where it was */
    assert_int_equal(t.mean_q4, 0);
    assert_int_equal(ss_innovation_limit(&t, &m), 50);

    m.innovation_limit_raw = INT32_MAX;
    ss_innovation_init(&t, &m);
    assert_int_equal(ss_innovation_limit(&t, &m), INT32_MAX);
    assert_int_equal(ss_innovation_step(&t, &m, 0, INT32_MAX, true, 0), 0);
    assert_int_equal(ss_innovation_step(&t, &m, -1, INT32_MAX, true, 0),
                     SS_MLP_STATUS_INCONSISTENT);
    assert_int_equal(ss_innovation_step(&t, &m, INT32_MAX, -1, true, 0),
                     SS_MLP_STATUS_INCONSISTENT);
    assert_int_equal(t.mean_q4, 0);
}

/* The start: the card's limit over the gain, so the first limit is the card's. */
static void test_init(void **state)
{
    (void)state;
    ss_innovation_t t = {12345};
    ss_model_t m = model_learning(778, 61, 1024, 2);
    ss_innovation_init(&t, &m);
    assert_int_equal(t.mean_q4, 3112); /* 778 * 4096 / 1024 */
    assert_int_equal(ss_innovation_limit(&t, &m), 778);

    /* a gain that does not divide: 778 * 4096 / 300 = 10622.29, rounded up to 10623, so the
     * limit 10623 * 300 >> 12 = 778.05 -> 778 is the card's (rounded down it would be 777) */
    m = model_learning(778, 61, 300, 2);
    ss_innovation_init(&t, &m);
    assert_int_equal(t.mean_q4, 10623);
    assert_int_equal(ss_innovation_limit(&t, &m), 778);

    /* the extremes ss_model_check allows: gain 1.0 with the largest limit (16 x 2^19 = 2^23),
     * gain 16.0 */
    m = model_learning(SS_MODEL_INNOVATION_LEARN_MAX_RAW, 1, 256, 8);
    ss_innovation_init(&t, &m);
    assert_int_equal(t.mean_q4, 1 << 23);
    assert_int_equal(ss_innovation_limit(&t, &m), SS_MODEL_INNOVATION_LEARN_MAX_RAW);
    m = model_learning(778, 778, 4096, 1);
    ss_innovation_init(&t, &m);
    assert_int_equal(t.mean_q4, 778);
    assert_int_equal(ss_innovation_limit(&t, &m), 778);

    /* nothing to learn: no floor, no limit, no model */
    t.mean_q4 = 12345;
    m = model_fixed(778);
    ss_innovation_init(&t, &m);
    assert_int_equal(t.mean_q4, 0);
    t.mean_q4 = 12345;
    m = model_learning(0, 0, 0, 0);
    ss_innovation_init(&t, &m);
    assert_int_equal(t.mean_q4, 0);
    t.mean_q4 = 12345;
    ss_innovation_init(&t, NULL);
    assert_int_equal(t.mean_q4, 0);
    assert_int_equal(ss_innovation_limit(&t, NULL), 0);
}

/* Limit 778, floor 61, gain 4.0, shift 2, |d| = 10 on every pair: u = min(10, limit) = 10,
 * 16 u = 160, and each step is -((mean - 160) >> 2), the limit mean * 1024 >> 12 = mean / 4:
 *   start 3112, limit 778
 *   1: delta -2952, step -738 -> 2374, limit 593 (593.5)
 *   2: delta -2214, step -553 -> 1821, limit 455 (floor division would give -554, 1820)
 *   3: delta -1661, step -415 -> 1406, limit 351
 *   4: delta -1246, step -311 -> 1095, limit 273
 *   5: delta  -935, step -233 ->  862, limit 215
 *  12: 255, limit 63;  13: 232, 232 / 4 = 58 < 61: the floor, 61
 * and the mean settles at 163 (delta -3, step 0), the limit at the floor. */
static void test_learns_down_to_the_floor(void **state)
{
    (void)state;
    const ss_model_t m = model_learning(778, 61, 1024, 2);
    ss_innovation_t t;
    ss_innovation_init(&t, &m);
    static const int32_t want_mean[] = {2374, 1821, 1406, 1095, 862, 687, 556,
                                        457,  383,  328,  286,  255, 232};
    static const int32_t want_limit[] = {593, 455, 351, 273, 215, 171, 139,
                                         114, 95,  82,  71,  63,  61};
    for (unsigned i = 0; i < sizeof want_mean / sizeof want_mean[0]; i++) {
        assert_int_equal(step_mag(&t, &m, 10), 0);
        assert_int_equal(t.mean_q4, want_mean[i]);
        assert_int_equal(ss_innovation_limit(&t, &m), want_limit[i]);
    }
    for (unsigned i = 0; i < 100u; i++) {
        assert_int_equal(step_mag(&t, &m, 10), 0);
        assert_int_equal(ss_innovation_limit(&t, &m), 61);
    }
    assert_int_equal(t.mean_q4, 163);
    /* at the floor: strict > */
    assert_int_equal(step_mag(&t, &m, 61), 0);
    assert_int_equal(t.mean_q4, 163 + ((976 - 163) >> 2)); /* u 61: 366 */
    assert_int_equal(t.mean_q4, 366);
    assert_int_equal(ss_innovation_limit(&t, &m), 91);
    assert_int_equal(step_mag(&t, &m, 92), SS_MLP_STATUS_INCONSISTENT);
}

/* A large |d| (a terrain step) moves the mean by one limit's worth, not its own. */
static void test_large_step_clipped_at_the_limit(void **state)
{
    (void)state;
    const ss_model_t m = model_learning(778, 61, 1024, 2);
    ss_innovation_t t = {163}; /* settled at |d| = 10: limit 61 (the floor) */
    assert_int_equal(ss_innovation_limit(&t, &m), 61);
    /* u = 61, not 10000: 163 + ((976 - 163) >> 2) = 366 (unclipped: 40122, the card's limit) */
    assert_int_equal(ss_innovation_step(&t, &m, 10000, 20000, true, 0), SS_MLP_STATUS_INCONSISTENT);
    assert_int_equal(t.mean_q4, 366);
    assert_int_equal(ss_innovation_limit(&t, &m), 91);
    /* the same for a step down, and for the widest int32 pair (UBSan watches) */
    assert_int_equal(ss_innovation_step(&t, &m, 20000, 10000, true, 0), SS_MLP_STATUS_INCONSISTENT);
    assert_int_equal(t.mean_q4, 366 + ((1456 - 366) >> 2)); /* u 91: 638 */
    assert_int_equal(ss_innovation_limit(&t, &m), 159);
    assert_int_equal(ss_innovation_step(&t, &m, INT32_MIN, INT32_MAX, true, 0),
                     SS_MLP_STATUS_INCONSISTENT);
    assert_int_equal(t.mean_q4, 638 + ((2544 - 638) >> 2)); /* u 159: 1114 */
    /* a run of them climbs back to the card's limit and stops there */
    for (unsigned i = 0; i < 100u; i++) {
        (void)ss_innovation_step(&t, &m, INT32_MAX, INT32_MIN, true, 0);
    }
    assert_int_equal(ss_innovation_limit(&t, &m), 778);
    /* u = 778 on every pair: the mean stops 3 short of 16 x 778 = 12448 (3 >> 2 = 0) */
    assert_int_equal(t.mean_q4, 12445);

    /* the largest limit and gain 1.0: 16 u = 2^23 at most, nothing wraps */
    const ss_model_t big = model_learning(SS_MODEL_INNOVATION_LEARN_MAX_RAW, 1, 256, 1);
    ss_innovation_init(&t, &big);
    assert_int_equal(ss_innovation_step(&t, &big, INT32_MIN, INT32_MAX, true, 0),
                     SS_MLP_STATUS_INCONSISTENT);
    assert_int_equal(t.mean_q4, 1 << 23);
    assert_int_equal(ss_innovation_step(&t, &big, 0, 0, true, 0), 0);
    assert_int_equal(t.mean_q4, 1 << 22);
    assert_int_equal(ss_innovation_limit(&t, &big), 1 << 18);
}

/* A pair that does not teach (an estimate outside the trained region) is judged on the limit
 * in force and leaves the learned mean as it was. */
static void test_a_pair_that_does_not_teach(void **state)
{
    (void)state;
    const ss_model_t m = model_learning(778, 61, 1024, 2);
    ss_innovation_t t;
    ss_innovation_init(&t, &m);
    assert_int_equal(ss_innovation_step(&t, &m, 10000, 10010, false, 0), 0);
    assert_int_equal(t.mean_q4, 3112);
    assert_int_equal(ss_innovation_step(&t, &m, 10000, 10779, false, 0),
                     SS_MLP_STATUS_INCONSISTENT);
    assert_int_equal(t.mean_q4, 3112);
    assert_int_equal(ss_innovation_step(&t, &m, 10000, 10010, true, 0),
                     0); /* the same |d| teaches */
    assert_int_equal(t.mean_q4, 2374);
}

/* The flag uses the limit before this pair's update. */
static void test_flag_decided_before_the_update(void **state)
{
    (void)state;
    const ss_model_t m = model_learning(778, 61, 1024, 2);
    ss_innovation_t t;
    ss_innovation_init(&t, &m);
    assert_int_equal(step_mag(&t, &m, 10), 0); /* 2374, limit 593 */
    assert_int_equal(ss_innovation_limit(&t, &m), 593);
    /* 594 > 593: flagged, though the update (u 593: 2374 + 1778 = 4152) lifts the limit to 778 */
    assert_int_equal(step_mag(&t, &m, 594), SS_MLP_STATUS_INCONSISTENT);
    assert_int_equal(t.mean_q4, 4152);
    assert_int_equal(ss_innovation_limit(&t, &m), 778);
    assert_int_equal(step_mag(&t, &m, 594), 0);

    /* at the limit exactly: not flagged */
    t.mean_q4 = 2374;
    assert_int_equal(ss_innovation_step(&t, &m, 10593, 10000, true, 0), 0);
    assert_int_equal(t.mean_q4, 4152);
}

/* The step is truncated toward zero in both directions: a mean above 16 |d| stays above it by
 * up to 2^shift - 1, one below climbs to within as much. */
static void test_step_truncated_toward_zero(void **state)
{
    (void)state;
    const ss_model_t m = model_learning(778, 1, 256, 3); /* gain 1.0: limit = mean >> 4 */
    ss_innovation_t t = {167};                           /* limit 10 */
    /* |d| 0: delta -167, -(167 >> 3) = -20 (floor division: -21) -> 147 */
    assert_int_equal(step_mag(&t, &m, 0), 0);
    assert_int_equal(t.mean_q4, 147);
    t.mean_q4 = 7;
    assert_int_equal(step_mag(&t, &m, 0), 0); /* -(7 >> 3) = 0 (floor division: -1) */
    assert_int_equal(t.mean_q4, 7);
    /* up: |d| 1 (u 1, 16 u = 16; limit 7 >> 4 = 0, the floor 1, and 1 > 1 is not flagged):
     * delta 9, 9 >> 3 = 1 -> 8, then 8 >> 3 = 1 -> 9, then 7 >> 3 = 0: stays */
    assert_int_equal(step_mag(&t, &m, 1), 0);
    assert_int_equal(t.mean_q4, 8);
    assert_int_equal(step_mag(&t, &m, 1), 0);
    assert_int_equal(t.mean_q4, 9);
    assert_int_equal(step_mag(&t, &m, 1), 0);
    assert_int_equal(t.mean_q4, 9);
}

/* A model without the check: 0, and the state is left as it was. */
static void test_no_check_leaves_the_state(void **state)
{
    (void)state;
    ss_innovation_t t = {4321};
    assert_int_equal(ss_innovation_step(&t, NULL, 0, 65535, true, 0), 0);
    assert_int_equal(t.mean_q4, 4321);
    assert_int_equal(ss_innovation_limit(&t, NULL), 0);
    ss_model_t m = model_learning(0, 61, 1024, 2); /* limit 0: the floor is unused */
    assert_int_equal(ss_innovation_step(&t, &m, 0, 65535, true, 0), 0);
    assert_int_equal(ss_innovation_step(&t, &m, INT32_MIN, INT32_MAX, true, 0), 0);
    assert_int_equal(t.mean_q4, 4321);
    assert_int_equal(ss_innovation_limit(&t, &m), 0);
    m.innovation_limit_raw = -1; /* ss_model_check refuses it; still no check */
    assert_int_equal(ss_innovation_step(&t, &m, 0, 65535, true, 0), 0);
    assert_int_equal(t.mean_q4, 4321);
    assert_int_equal(ss_innovation_limit(&t, &m), 0);
    /* a fixed limit flags without touching the state either */
    m = model_fixed(50);
    assert_int_equal(ss_innovation_step(&t, &m, 0, 65535, true, 0), SS_MLP_STATUS_INCONSISTENT);
    assert_int_equal(t.mean_q4, 4321);
}

/* floor = limit: learning moves the mean, never the limit. */
static void test_floor_at_the_limit(void **state)
{
    (void)state;
    const ss_model_t m = model_learning(100, 100, 1024, 1);
    ss_innovation_t t;
    ss_innovation_init(&t, &m);
    assert_int_equal(t.mean_q4, 400);
    for (unsigned i = 0; i < 20u; i++) {
        assert_int_equal(step_mag(&t, &m, 0), 0);
        assert_int_equal(ss_innovation_limit(&t, &m), 100);
    }
    assert_int_equal(t.mean_q4, 1); /* 400 -> 200 -> ... -> 7 -> 4 -> 2 -> 1, then -(1 >> 1) = 0 */
    assert_int_equal(step_mag(&t, &m, 100), 0);
    assert_int_equal(step_mag(&t, &m, 101), SS_MLP_STATUS_INCONSISTENT);
}

/* With a switch-noise network the mean learns |noise| x scale / 2^16, not |d|: a pair at
 * |d| 500 with a residual of 20 us (x 1.5: 30) moves the mean toward 30; ss_innovation_step is
 * ss_innovation_flag then ss_innovation_learn; without the network noise_us is unused. */
static void test_switch_noise_teaches_in_place_of_d(void **state)
{
    (void)state;
    ss_model_t m = model_learning(800, 60, 1280u, 1u);
    ss_model_t net;
    memset(&net, 0, sizeof net);
    m.noise_net = &net; /* never run here: only its presence and the scale matter */
    m.noise_scale_q16 = 3u * 65536u / 2u;
    assert_int_equal(ss_innovation_noise_taught(&m, 100), 150);
    assert_int_equal(ss_innovation_noise_taught(&m, -101), 151);
    assert_int_equal(ss_innovation_noise_taught(&m, INT32_MIN), INT32_MAX); /* saturated */
    ss_innovation_t t;
    ss_innovation_init(&t, &m);
    const int32_t mean0 = t.mean_q4;
    assert_int_equal(ss_innovation_flag(&t, &m, 10000, 10500), 0);
    ss_innovation_learn(&t, &m, 10000, 10500, true, 20);
    assert_int_equal(t.mean_q4, mean0 - ((mean0 - (30 << 4)) >> 1));
    ss_innovation_learn(&t, &m, 10000, 10500, false, 20); /* a pair that does not teach */
    assert_int_equal(t.mean_q4, mean0 - ((mean0 - (30 << 4)) >> 1));
    for (int k = 0; k < 12; k++) {
        (void)ss_innovation_step(&t, &m, 10000, 10500, true, 20);
    }
    assert_int_equal(ss_innovation_limit(&t, &m), 150); /* gain x 30, above the floor */
    assert_int_equal(ss_innovation_step(&t, &m, 10000, 10500, true, 20),
                     SS_MLP_STATUS_INCONSISTENT);
    /* the same pairs without the network: |d| 500 teaches, the limit stays above it */
    ss_model_t plain = model_learning(800, 60, 1280u, 1u);
    ss_innovation_init(&t, &plain);
    for (int k = 0; k < 12; k++) {
        assert_int_equal(ss_innovation_step(&t, &plain, 10000, 10500, true, 20), 0);
    }
    assert_int_equal(ss_innovation_pair_noise(&plain, NULL, NULL), 0);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_fixed_limit),
        cmocka_unit_test(test_init),
        cmocka_unit_test(test_learns_down_to_the_floor),
        cmocka_unit_test(test_large_step_clipped_at_the_limit),
        cmocka_unit_test(test_a_pair_that_does_not_teach),
        cmocka_unit_test(test_flag_decided_before_the_update),
        cmocka_unit_test(test_step_truncated_toward_zero),
        cmocka_unit_test(test_no_check_leaves_the_state),
        cmocka_unit_test(test_floor_at_the_limit),
        cmocka_unit_test(test_switch_noise_teaches_in_place_of_d),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
