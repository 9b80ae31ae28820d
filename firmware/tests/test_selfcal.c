/* Timing-bias self-calibration: the filter's integer arithmetic worked out by hand, the commands,
 * the input correction at the int32 edges, ss_selfcal_estimate against ss_mlp_infer, and a
 * constant bias learned by ss_selfcal_observe through a hand-made network whose output is the bias
 * left in its inputs. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>
#include <cmocka.h>

#include "model_default.h"
#include "ss_mlp.h"
#include "ss_selfcal.h"

/* ---- hand-made networks ---- */

/* The check: 7 inputs, x_k = raw_k - offset_k exactly (mult 2, shift 1) for t_flight and
 * t_stance, the rest unused; one layer 8 -> 1 with e = (x0 - x1) / 2. With true durations at the
 * offsets, T_f = Tf + b and T_s = Ts - b give e = b. */
#define TRUE_FLIGHT_US 400000
#define TRUE_STANCE_US 180000
static const int16_t k_check_w[8] = {1, -1, 0, 0, 0, 0, 0, 0};
static const int32_t k_check_b[1] = {0};
static const ss_dense_t k_check_layer[1] = {{8, 1, k_check_w, k_check_b, 1, 1, 0}};

/* The estimator: 7 inputs mapped the same way, one layer 8 -> 4 copying x0, x1, x4 and 0: its
 * outputs show which durations it was given. */
static const int16_t k_est_w[32] = {
    2, 0, 0, 0, 0, 0, 0, 0, /* out0 = x0 (t_flight - TRUE_FLIGHT_US) */
    0, 2, 0, 0, 0, 0, 0, 0, /* out1 = x1 (t_stance - TRUE_STANCE_US, clamped at 0) */
    0, 0, 0, 0, 2, 0, 0, 0, /* out2 = x4 (t_stance_prev - TRUE_STANCE_US) */
    0, 0, 0, 0, 0, 0, 0, 0,
};
static const int32_t k_est_b[4] = {0, 0, 0, 0};
static const ss_dense_t k_est_layer[1] = {{8, 4, k_est_w, k_est_b, 1, 1, 0}};

static ss_model_t check_net;
static ss_model_t est_net;
/* The linked model with self-calibration off, whatever the linked model can do. */
static ss_model_t plain_default;

static void map_inputs(ss_model_t *m)
{
    for (unsigned k = 0; k < SS_MLP_MAX_INPUTS; k++) {
        const bool duration = k == 0u || k == 1u || k == 4u;
        m->in_offset[k] = k == 0u ? TRUE_FLIGHT_US : duration ? TRUE_STANCE_US : 0;
        m->in_mult[k] = duration ? 2 : 0;
        m->in_shift[k] = 1;
        m->in_min[k] = INT32_MIN;
        m->in_max[k] = INT32_MAX;
    }
}

static int nets_setup(void **state)
{
    (void)state;
    plain_default = ss_model_default;
    plain_default.selfcal_window = 0;
    memset(&check_net, 0, sizeof check_net);
    check_net.model_id = 2;
    check_net.n_inputs = 7;
    check_net.n_layers = 1;
    check_net.layers = k_check_layer;
    map_inputs(&check_net);
    check_net.out_mult[0] = 2; /* out = y */
    check_net.out_shift[0] = 1;

    memset(&est_net, 0, sizeof est_net);
    est_net.model_id = 3;
    est_net.n_inputs = 7;
    est_net.n_layers = 1;
    est_net.layers = k_est_layer;
    map_inputs(&est_net);
    for (unsigned k = 0; k < SS_MLP_N_OUTPUTS; k++) {
        est_net.out_mult[k] = 2; /* out = y */
        est_net.out_shift[k] = 1;
    }
    est_net.check = &check_net;
    est_net.check_limit_us = 100;
    est_net.selfcal_net = &check_net; /* the same hand-made network measures the bias */
    est_net.selfcal_window = 16;
    est_net.selfcal_clip_us = 5000;
    est_net.selfcal_noise_us = 400;
    assert_int_equal(ss_model_check(&est_net), SS_MODEL_OK);
    return 0;
}

static ss_selfcal_t learning(uint16_t window, int32_t clip, int32_t noise)
{
    nets_setup(NULL);
    est_net.selfcal_window = window;
    est_net.selfcal_clip_us = clip;
    est_net.selfcal_noise_us = noise;
    ss_selfcal_t c;
    ss_selfcal_init(&c, &est_net, 0, false);
    assert_int_equal(c.state, SS_SELFCAL_LEARNING);
    return c;
}

/* ---- the filter ---- */

static void test_init_states_and_clamp(void **state)
{
    (void)state;
    ss_selfcal_t c;
    ss_selfcal_init(&c, &est_net, 50000, false);
    assert_int_equal(c.state, SS_SELFCAL_LEARNING);
    assert_int_equal(ss_selfcal_bias_us(&c), SS_SELFCAL_MAX_BIAS_US);
    assert_int_equal(c.initial_q8, SS_SELFCAL_MAX_BIAS_US * 256);
    assert_int_equal(c.window, 16);
    assert_int_equal(c.n, 0);
    ss_selfcal_init(&c, &est_net, -50000, true);
    assert_int_equal(c.state, SS_SELFCAL_FROZEN);
    assert_int_equal(ss_selfcal_bias_us(&c), -SS_SELFCAL_MAX_BIAS_US);
    /* no bias network, window 0, no model: unavailable, the configured bias still applied */
    ss_selfcal_init(&c, &plain_default, 1500, false);
    assert_int_equal(c.state, SS_SELFCAL_UNAVAILABLE);
    assert_int_equal(ss_selfcal_bias_us(&c), 1500);
    ss_model_t no_net = est_net;
    no_net.selfcal_net = NULL;
    ss_selfcal_init(&c, &no_net, 0, false);
    assert_int_equal(c.state, SS_SELFCAL_UNAVAILABLE);
    ss_selfcal_init(&c, NULL, -7, true);
    assert_int_equal(c.state, SS_SELFCAL_UNAVAILABLE);
    assert_int_equal(ss_selfcal_bias_us(&c), -7);
}

static void test_bias_us_rounds_half_up(void **state)
{
    (void)state;
    ss_selfcal_t c;
    ss_selfcal_init(&c, NULL, 0, false);
    c.n = 1; /* an average to apply: noise 0 applies it whole */
    const int32_t q8[] = {127, 128, 383, 384, -127, -128, -129, -384, -385};
    const int32_t us[] = {0, 1, 1, 2, 0, 0, -1, -1, -2};
    for (unsigned k = 0; k < sizeof q8 / sizeof q8[0]; k++) {
        c.bias_q8 = q8[k];
        assert_int_equal(ss_selfcal_bias_us(&c), us[k]);
    }
}

static void test_update_rounds_half_away_from_zero(void **state)
{
    (void)state;
    ss_selfcal_t c = learning(1024, 32767, 0);
    /* n = 1: the whole innovation */
    assert_true(ss_selfcal_update(&c, 1000, true));
    assert_int_equal(c.n, 1);
    assert_int_equal(c.bias_q8, 256000);
    /* n = 2: 256 * -3 / 2 = -384 exactly */
    assert_true(ss_selfcal_update(&c, -3, true));
    assert_int_equal(c.bias_q8, 256000 - 384);
    /* n = 3: the stride measures 999 + 2 us (the correction it saw, rounded) against the average
     * 998.5 us: 640 / 3 = 213.33 -> 213 */
    assert_true(ss_selfcal_update(&c, 2, true));
    assert_int_equal(c.bias_q8, 256000 - 384 + 213);
    c.bias_q8 = 0;
    c.n = 2; /* next n = 3: -512 / 3 = -170.67 -> -171 */
    assert_true(ss_selfcal_update(&c, -2, true));
    assert_int_equal(c.bias_q8, -171);
    /* exact halves at n = 512: 256 / 512 = 0.5 -> 1, -768 / 512 = -1.5 -> -2 (half up would
     * give -1, truncation -1) */
    c.bias_q8 = 0;
    c.n = 511;
    assert_true(ss_selfcal_update(&c, 1, true));
    assert_int_equal(c.bias_q8, 1);
    c.bias_q8 = 0;
    c.n = 511;
    assert_true(ss_selfcal_update(&c, -3, true));
    assert_int_equal(c.bias_q8, -2);
    c.bias_q8 = 0;
    c.n = 511;
    assert_true(ss_selfcal_update(&c, -1, true));
    assert_int_equal(c.bias_q8, -1);
    c.n = 511;
    assert_true(ss_selfcal_update(&c, 0, true));
    assert_int_equal(c.bias_q8, -1);
    assert_int_equal(c.updates, 8);
    assert_int_equal(c.skipped, 0);
}

static void test_update_caps_n_at_the_window_and_clamps(void **state)
{
    (void)state;
    ss_selfcal_t c = learning(4, 32767, 0);
    for (int k = 0; k < 10; k++) {
        assert_true(ss_selfcal_update(&c, 1200, true));
    }
    assert_int_equal(c.n, 4);
    /* whole microseconds throughout: 1200 * 256 / n for n = 1, 2, 3, then seven times / 4 */
    assert_int_equal(c.bias_q8, 307200 + 153600 + 102400 + 7 * 76800);
    assert_int_equal(ss_selfcal_bias_us(&c), 4300);
    /* at the window the step stays e / 4: e = 4 moves by 256 (1 us) */
    assert_true(ss_selfcal_update(&c, 4, true));
    assert_int_equal(c.bias_q8, 307200 + 153600 + 102400 + 7 * 76800 + 256);
    /* a huge innovation runs into the clamp */
    c = learning(1, 32767, 0);
    for (int k = 0; k < 3; k++) {
        assert_true(ss_selfcal_update(&c, 32767, true));
    }
    assert_int_equal(c.bias_q8, SS_SELFCAL_MAX_BIAS_US * 256);
    assert_true(ss_selfcal_update(&c, -32767, true));
    assert_true(ss_selfcal_update(&c, -32767, true));
    assert_int_equal(c.bias_q8, -SS_SELFCAL_MAX_BIAS_US * 256);
}

static void test_clipped_and_unusable_innovations_skipped(void **state)
{
    (void)state;
    ss_selfcal_t c = learning(8, 1000, 0);
    assert_false(ss_selfcal_update(&c, 1001, true));
    assert_false(ss_selfcal_update(&c, -1001, true));
    assert_false(ss_selfcal_update(&c, INT32_MIN, true));
    assert_false(ss_selfcal_update(&c, INT32_MAX, true));
    assert_false(ss_selfcal_update(&c, 10, false));
    assert_int_equal(c.n, 0);
    assert_int_equal(c.bias_q8, 0);
    assert_int_equal(c.skipped, 5);
    assert_true(ss_selfcal_update(&c, 1000, true)); /* at the limit: taken */
    assert_true(ss_selfcal_update(&c, -1000, true));
    assert_int_equal(c.n, 2);
    assert_int_equal(c.bias_q8, 1000 * 256 - 1000 * 128);
    assert_int_equal(c.updates, 2);
}

static void test_outliers_are_gated_and_a_moved_bias_reacquired(void **state)
{
    (void)state;
    ss_selfcal_t c = learning(64, 5000, 100);       /* gate 4 x 100 = 400 us */
    assert_true(ss_selfcal_update(&c, 4000, true)); /* n = 0: no gate yet */
    /* the average 4000 us applied less its variance over itself, 100^2 / 4000 = 2.5 us */
    assert_int_equal(ss_selfcal_bias_us(&c), 3998);
    /* measured 3998 + 400 = 4398 us, 398 from the average: inside the gate, taken; the average
     * 4199 us, applied less 100^2 / 2 / 4199 = 1.19 us */
    assert_true(ss_selfcal_update(&c, 400, true));
    assert_int_equal(ss_selfcal_bias_us(&c), 4198);
    for (unsigned k = 1; k < SS_SELFCAL_REACQUIRE; k++) {
        assert_false(ss_selfcal_update(&c, -401, true)); /* 402 us from the average */
        assert_int_equal(c.outliers, k);
    }
    assert_int_equal(ss_selfcal_bias_us(&c), 4198);
    assert_int_equal(c.n, 2);
    assert_int_equal(c.skipped, SS_SELFCAL_REACQUIRE - 1u);
    /* an unusable or clipped stride neither counts nor breaks the run */
    assert_false(ss_selfcal_update(&c, -401, false));
    assert_false(ss_selfcal_update(&c, 5001, true));
    assert_int_equal(c.outliers, SS_SELFCAL_REACQUIRE - 1u);
    /* the eighth in a row: the bias moved; the average starts again from this stride */
    assert_true(ss_selfcal_update(&c, -3000, true));
    assert_int_equal(c.n, 1);
    assert_int_equal(c.outliers, 0);
    /* the average 1198 us (4198 - 3000), applied less 100^2 / 1198 = 8.3 us */
    assert_int_equal(ss_selfcal_bias_us(&c), 1190);
    /* an innovation inside the gate ends a run of outliers */
    assert_false(ss_selfcal_update(&c, 900, true));
    assert_false(ss_selfcal_update(&c, 900, true));
    assert_true(ss_selfcal_update(&c, 100, true));
    assert_int_equal(c.outliers, 0);
    assert_int_equal(c.n, 2);
    /* noise 0: no gate */
    c = learning(64, 5000, 0);
    assert_true(ss_selfcal_update(&c, 10, true));
    assert_true(ss_selfcal_update(&c, 4000, true));
}

static void test_frozen_and_unavailable_do_not_learn(void **state)
{
    (void)state;
    ss_selfcal_t c;
    ss_selfcal_init(&c, &est_net, 300, true);
    assert_false(ss_selfcal_update(&c, 50, true));
    assert_int_equal(ss_selfcal_bias_us(&c), 300);
    assert_int_equal(c.n, 0);
    assert_int_equal(c.skipped, 0); /* counted only while learning */
    ss_selfcal_learn(&c);
    assert_int_equal(c.state, SS_SELFCAL_LEARNING);
    assert_true(ss_selfcal_update(&c, 50, true));
    /* the average moved to 350 us, 50 from the configured 300: within its 400 us std, so not
     * applied */
    assert_int_equal(c.bias_q8, 350 * 256);
    assert_int_equal(ss_selfcal_bias_us(&c), 300);
    ss_selfcal_freeze(&c);
    assert_int_equal(c.state, SS_SELFCAL_FROZEN);
    assert_false(ss_selfcal_update(&c, 50, true));
    assert_int_equal(c.bias_q8, 350 * 256);

    ss_selfcal_init(&c, &plain_default, 300, false);
    assert_false(ss_selfcal_update(&c, 50, true));
    ss_selfcal_learn(&c);
    assert_int_equal(c.state, SS_SELFCAL_UNAVAILABLE);
    assert_false(ss_selfcal_update(&c, 50, true));
    ss_selfcal_freeze(&c);
    ss_selfcal_reset(&c);
    assert_int_equal(c.state, SS_SELFCAL_UNAVAILABLE);
    assert_int_equal(ss_selfcal_bias_us(&c), 300);
    assert_int_equal(c.skipped + c.updates, 0);
}

static void test_reset_and_set(void **state)
{
    (void)state;
    ss_selfcal_t c;
    ss_selfcal_init(&c, &est_net, -120, false);
    assert_true(ss_selfcal_update(&c, 500, true));
    assert_true(ss_selfcal_update(&c, 500, true));
    ss_selfcal_freeze(&c);
    ss_selfcal_reset(&c);
    assert_int_equal(c.state, SS_SELFCAL_LEARNING);
    assert_int_equal(ss_selfcal_bias_us(&c), -120);
    assert_int_equal(c.n, 0);
    assert_int_equal(ss_selfcal_std_us(&c), SS_SELFCAL_STD_UNKNOWN);
    assert_true(ss_selfcal_update(&c, 20, true));
    ss_selfcal_set(&c, 1234);
    assert_int_equal(c.state, SS_SELFCAL_FROZEN);
    assert_int_equal(ss_selfcal_bias_us(&c), 1234);
    assert_int_equal(c.n, 0);
    ss_selfcal_set(&c, 30000);
    assert_int_equal(ss_selfcal_bias_us(&c), SS_SELFCAL_MAX_BIAS_US);
    ss_selfcal_set(&c, INT32_MIN);
    assert_int_equal(ss_selfcal_bias_us(&c), -SS_SELFCAL_MAX_BIAS_US);
    ss_selfcal_reset(&c); /* the start value, not the last set */
    assert_int_equal(ss_selfcal_bias_us(&c), -120);
    /* unavailable: set still changes the correction, not the state */
    ss_selfcal_init(&c, &plain_default, 0, false);
    ss_selfcal_set(&c, 777);
    assert_int_equal(c.state, SS_SELFCAL_UNAVAILABLE);
    assert_int_equal(ss_selfcal_bias_us(&c), 777);
}

static void test_the_correction_is_the_average_shrunk_towards_the_prior(void **state)
{
    (void)state;
    ss_selfcal_t c = learning(64, 5000, 400);
    ss_selfcal_set(&c, 1000); /* the prior */
    ss_selfcal_learn(&c);
    c.n = 16;               /* std 400 / 4 = 100 us */
    c.bias_q8 = 1050 * 256; /* 50 us from the prior: within one std, not applied */
    assert_int_equal(ss_selfcal_applied_q8(&c), 1000 * 256);
    c.bias_q8 = 1100 * 256; /* exactly one std: still not */
    assert_int_equal(ss_selfcal_bias_us(&c), 1000);
    c.bias_q8 = 1400 * 256; /* 400 us above: applied less 100^2 / 400 = 25 us */
    assert_int_equal(ss_selfcal_applied_q8(&c), 1375 * 256);
    c.bias_q8 = 600 * 256; /* and below, towards the prior too */
    assert_int_equal(ss_selfcal_applied_q8(&c), 625 * 256);
    c.noise_us = 4;             /* std 1 us: var = 65536 in 1/65536 us^2 */
    c.bias_q8 = 1003 * 256 + 7; /* d = 775 / 256 us: var / d = 84.56, C division -> 84 */
    assert_int_equal(ss_selfcal_applied_q8(&c), 1003 * 256 + 7 - 84);
    c.noise_us = 0; /* a filter without noise applies its average whole */
    assert_int_equal(ss_selfcal_applied_q8(&c), 1003 * 256 + 7);
    c.n = 0; /* nothing averaged: the prior */
    assert_int_equal(ss_selfcal_applied_q8(&c), 1000 * 256);
}

static void test_a_deviation_within_the_deadband_is_not_applied(void **state)
{
    (void)state;
    nets_setup(NULL);
    est_net.selfcal_deadband_us = 120;
    ss_selfcal_t c;
    ss_selfcal_init(&c, &est_net, 0, false);
    assert_int_equal(c.deadband_us, 120);
    c.n = 16;              /* std 400 / 4 = 100 us: var 10000, with the deadband 10000 + 14400 */
    c.bias_q8 = 150 * 256; /* beyond one std, inside sqrt(24400) = 156.2 us: not applied */
    assert_int_equal(ss_selfcal_applied_q8(&c), 0);
    c.bias_q8 = -156 * 256; /* 156^2 = 24336 <= 24400: still not */
    assert_int_equal(ss_selfcal_applied_q8(&c), 0);
    c.bias_q8 = 157 * 256; /* 24649 > 24400: applied, shrunk by var alone: 10000 / 157 */
    /* floor(10000 * 65536 / (157 * 256)) = floor(16305.7) */
    assert_int_equal(ss_selfcal_applied_q8(&c), 157 * 256 - 16305);
    c.bias_q8 = 400 * 256; /* a real bias loses var / d = 25 us, as without the deadband */
    assert_int_equal(ss_selfcal_applied_q8(&c), 375 * 256);
    c.deadband_us = 0; /* no deadband: one std is the bound again */
    c.bias_q8 = 150 * 256;
    assert_int_equal(ss_selfcal_applied_q8(&c), 150 * 256 - 17066); /* floor(10000 * 256 / 150) */
    est_net.selfcal_deadband_us = 40000; /* beyond the checked range: clamped */
    ss_selfcal_init(&c, &est_net, 0, false);
    assert_int_equal(c.deadband_us, SS_MODEL_SELFCAL_MAX_US);
    est_net.selfcal_deadband_us = 0;
}

static void test_std_us(void **state)
{
    (void)state;
    ss_selfcal_t c = learning(1024, 32767, 300);
    assert_int_equal(ss_selfcal_std_us(&c), 0xFFFF); /* unknown */
    const uint16_t n[] = {1, 3, 4, 9, 1024};
    /* floor(sqrt(90000 / n)): 300; 30000 -> 173 (173^2 = 29929); 150; 100; 87 -> 9 */
    const uint16_t want[] = {300, 173, 150, 100, 9};
    for (unsigned k = 0; k < sizeof n / sizeof n[0]; k++) {
        c.n = n[k];
        assert_int_equal(ss_selfcal_std_us(&c), want[k]);
    }
    c = learning(8, 32767, 32767);
    c.n = 1;
    assert_int_equal(ss_selfcal_std_us(&c), 32767);
    c.n = 7; /* 1073676289 / 7 = 153382327 -> 12384 (12384^2 = 153363456) */
    assert_int_equal(ss_selfcal_std_us(&c), 12384);
    c = learning(8, 32767, 0);
    c.n = 3;
    assert_int_equal(ss_selfcal_std_us(&c), 0);
    c.noise_us = 65535; /* beyond the checked range: capped, never "unknown" */
    c.n = 1;
    assert_int_equal(ss_selfcal_std_us(&c), SS_SELFCAL_STD_MAX);
}

static void test_correct_saturates_at_int32(void **state)
{
    (void)state;
    ss_selfcal_t c;
    ss_selfcal_init(&c, NULL, SS_SELFCAL_MAX_BIAS_US, false);
    const int32_t raw[7] = {INT32_MIN + 5, INT32_MAX - 5, 11, 12, INT32_MAX, 15, 16};
    int32_t out[8];
    memset(out, 0x5A, sizeof out);
    ss_selfcal_correct(&c, 7, raw, out);
    assert_int_equal(out[0], INT32_MIN);
    assert_int_equal(out[1], INT32_MAX);
    assert_int_equal(out[2], 11);
    assert_int_equal(out[3], 12);
    assert_int_equal(out[4], INT32_MAX);
    assert_int_equal(out[5], 15);
    assert_int_equal(out[6], 16);
    assert_int_equal(out[7], 0x5A5A5A5A); /* nothing past the inputs */

    ss_selfcal_set(&c, -SS_SELFCAL_MAX_BIAS_US);
    const int32_t raw2[7] = {INT32_MAX - 5, INT32_MIN + 5, 0, 0, INT32_MIN, 0, 0};
    ss_selfcal_correct(&c, 7, raw2, out);
    assert_int_equal(out[0], INT32_MAX);
    assert_int_equal(out[1], INT32_MIN);
    assert_int_equal(out[4], INT32_MIN);

    /* ordinary values, a four-input model (t_stance_prev untouched), in place */
    ss_selfcal_set(&c, 250);
    int32_t v[7] = {400000, 180000, 19000, 9000, 170000, 1, 2};
    ss_selfcal_correct(&c, 4, v, v);
    assert_int_equal(v[0], 399750);
    assert_int_equal(v[1], 180250);
    assert_int_equal(v[3], 9000);
    assert_int_equal(v[4], 170000);
}

/* ---- one stride: the estimate, then learning from it ---- */

static uint32_t lcg_state = 7u;
static uint32_t lcg(void)
{
    lcg_state = lcg_state * 1664525u + 1013904223u;
    return lcg_state;
}

static void random_inputs(const ss_model_t *m, int32_t raw[7], int n)
{
    static const int32_t edges[] = {INT32_MIN, -1, 0, 1, 150000, 400000, INT32_MAX};
    for (unsigned k = 0; k < 7u; k++) {
        const uint32_t r = lcg();
        if (n % 8 == 7) {
            raw[k] = edges[r % (sizeof edges / sizeof edges[0])];
        } else {
            const int64_t span = (int64_t)m->in_max[k] - m->in_min[k];
            raw[k] = (int32_t)(m->in_min[k] - span / 4 + (int64_t)(r % (uint32_t)(span * 3 / 2)));
        }
    }
}

static void test_estimate_is_infer_without_selfcal(void **state)
{
    (void)state;
    const ss_model_t *m = &plain_default;
    assert_int_equal(ss_model_check(m), SS_MODEL_OK);
    ss_selfcal_t c;
    ss_selfcal_init(&c, m, 0, false);
    int seen_inconsistent = 0, seen_consistent = 0;
    for (int n = 0; n < 5000; n++) {
        int32_t raw[7];
        random_inputs(m, raw, n);
        int32_t out[4], want[4];
        uint8_t st = 0xFF, want_st = 0xFF;
        assert_int_equal(ss_selfcal_estimate(&c, m, raw, out, &st), 0);
        assert_false(ss_selfcal_observe(&c, m, raw, out, true));
        assert_int_equal(ss_mlp_infer(m, raw, want, &want_st), 0);
        assert_memory_equal(out, want, sizeof out);
        assert_int_equal(st, want_st);
        seen_inconsistent |= (st & SS_MLP_STATUS_INCONSISTENT) != 0;
        seen_consistent |= (st & SS_MLP_STATUS_INCONSISTENT) == 0;
    }
    assert_true(seen_inconsistent && seen_consistent);
    assert_int_equal(ss_selfcal_bias_us(&c), 0);
    assert_int_equal(c.updates + c.skipped, 0);

    /* a configured bias on such a model: ss_mlp_infer of the corrected durations */
    ss_selfcal_init(&c, m, -850, false);
    for (int n = 0; n < 500; n++) {
        int32_t raw[7], fixed[7];
        random_inputs(m, raw, n);
        memcpy(fixed, raw, sizeof raw);
        fixed[0] = raw[0] > INT32_MAX - 850 ? INT32_MAX : raw[0] + 850;
        fixed[1] = raw[1] < INT32_MIN + 850 ? INT32_MIN : raw[1] - 850;
        fixed[4] = raw[4] < INT32_MIN + 850 ? INT32_MIN : raw[4] - 850;
        int32_t out[4], want[4];
        uint8_t st = 0, want_st = 0;
        ss_selfcal_estimate(&c, m, raw, out, &st);
        ss_mlp_infer(m, fixed, want, &want_st);
        assert_memory_equal(out, want, sizeof out);
        assert_int_equal(st, want_st);
    }
}

static void test_estimate_on_models_without_a_check(void **state)
{
    (void)state;
    ss_model_t plain = est_net;
    plain.check = NULL;
    plain.selfcal_net = NULL;
    plain.selfcal_window = 0;
    assert_int_equal(ss_model_check(&plain), SS_MODEL_OK);
    ss_selfcal_t c;
    ss_selfcal_init(&c, &plain, 100, false);
    const int32_t raw[7] = {400300, 179700, 0, 0, 179500, 0, 0};
    int32_t out[4];
    uint8_t st = 0xFF;
    assert_int_equal(ss_selfcal_estimate(&c, &plain, raw, out, &st), 0);
    assert_int_equal(out[0], 200); /* 400300 - 100 - 400000 */
    assert_int_equal(out[1], 0);   /* -200 clamped to the Y range */
    assert_int_equal(out[2], -400);
    assert_int_equal(st, SS_MLP_STATUS_SATURATED);
    /* four inputs: t_stance_prev is not an input and raw has only four */
    plain.n_inputs = 4;
    assert_int_equal(ss_model_check(&plain), SS_MODEL_OK);
    const int32_t raw4[4] = {400300, 180000, 0, 0};
    assert_int_equal(ss_selfcal_estimate(&c, &plain, raw4, out, &st), 0);
    assert_int_equal(out[0], 200);
    assert_int_equal(out[1], 100);
    assert_int_equal(out[2], 0);
}

static void test_constant_bias_is_learned(void **state)
{
    (void)state;
    const int32_t bias = 3000;
    ss_selfcal_t c;
    ss_selfcal_init(&c, &est_net, 0, false);
    /* the first stride: estimated with the estimate before it, then all of the innovation */
    const int32_t raw[7] = {TRUE_FLIGHT_US + bias,
                            TRUE_STANCE_US - bias,
                            19000,
                            9000,
                            TRUE_STANCE_US - bias,
                            19000,
                            9000};
    int32_t out[4];
    uint8_t st = 0;
    assert_int_equal(ss_selfcal_estimate(&c, &est_net, raw, out, &st), 0);
    assert_int_equal(st & SS_MLP_STATUS_INCONSISTENT, SS_MLP_STATUS_INCONSISTENT); /* e 3000 */
    assert_int_equal(out[0], bias);
    assert_int_equal(ss_selfcal_bias_us(&c), 0);
    assert_true(ss_selfcal_observe(&c, &est_net, raw, out, true));
    assert_int_equal(c.bias_q8, bias * 256);
    assert_int_equal(c.n, 1);
    /* one stride's average (std 400 us) is applied less 400^2 / 3000 = 53.3 us */
    assert_int_equal(ss_selfcal_bias_us(&c), 2947);
    ss_selfcal_estimate(&c, &est_net, raw, out, &st);
    /* consistent now (e 53 us, limit 100); the hand-made network's y outputs go below 0 */
    assert_int_equal(st, SS_MLP_STATUS_SATURATED);
    assert_int_equal(out[0], 53);
    assert_int_equal(out[2], -53);

    /* from a wrong start, with stride-to-stride noise on the flight: the average converges */
    ss_selfcal_init(&c, &est_net, -1500, false); /* e about 4500: inside the clip */
    for (int n = 0; n < 200; n++) {
        const int32_t noise = (int32_t)(lcg() % 801u) - 400; /* e carries half of it */
        int32_t r[7];
        memcpy(r, raw, sizeof r);
        r[0] += noise;
        const int32_t before = ss_selfcal_bias_us(&c);
        ss_selfcal_estimate(&c, &est_net, r, out, &st);
        /* the estimator saw the inputs corrected by the estimate before this stride */
        assert_int_equal(out[0], r[0] - before - TRUE_FLIGHT_US);
        assert_int_equal(out[2], raw[4] + before - TRUE_STANCE_US);
        assert_true(ss_selfcal_observe(&c, &est_net, r, out, true));
    }
    assert_int_equal(c.n, 16);
    assert_int_equal(c.updates, 200);
    assert_in_range(ss_selfcal_bias_us(&c), bias - 150, bias + 150);
    assert_int_equal(ss_selfcal_std_us(&c), 100); /* 400 / sqrt(16) */
}

static void test_observe_learns_only_from_usable_in_region_strides(void **state)
{
    (void)state;
    const int32_t raw[7] = {
        TRUE_FLIGHT_US + 900, TRUE_STANCE_US - 900, 0, 0, TRUE_STANCE_US - 900, 0, 0};
    int32_t out[4] = {0};
    uint8_t st = 0;
    ss_selfcal_t c;
    ss_selfcal_init(&c, &est_net, 0, false);
    assert_false(ss_selfcal_observe(&c, &est_net, raw, out, false));
    assert_int_equal(ss_selfcal_bias_us(&c), 0);
    assert_int_equal(c.skipped, 1);
    check_net.in_max[0] = TRUE_FLIGHT_US; /* the network's input outside its region */
    assert_false(ss_selfcal_observe(&c, &est_net, raw, out, true));
    assert_int_equal(ss_selfcal_bias_us(&c), 0);
    assert_int_equal(c.skipped, 2);
    /* the check's own bits stay out of the estimate (SATURATED is the estimator's Y clamp) */
    ss_selfcal_estimate(&c, &est_net, raw, out, &st);
    assert_int_equal(st & (SS_MLP_STATUS_OUT_OF_REGION | SS_MLP_STATUS_INCONSISTENT),
                     SS_MLP_STATUS_INCONSISTENT);
    check_net.in_max[0] = INT32_MAX;
    ss_selfcal_freeze(&c);
    assert_false(ss_selfcal_observe(&c, &est_net, raw, out, true));
    assert_int_equal(ss_selfcal_bias_us(&c), 0);
    assert_int_equal(c.skipped, 2);
    ss_selfcal_learn(&c);
    assert_true(ss_selfcal_observe(&c, &est_net, raw, out, true));
    assert_int_equal(c.bias_q8, 900 * 256);
    assert_int_equal(ss_selfcal_bias_us(&c), 722); /* less 400^2 / 900 = 177.8 us */
    /* an estimate in the model's learn corner teaches nothing */
    est_net.selfcal_corner_raw[0] = SS_MLP_XDOT_RAW_MAX;
    est_net.selfcal_corner_raw[1] = SS_MLP_Y_RAW_MAX;
    const int32_t low[4] = {0, 0, 0, 0};
    assert_false(ss_selfcal_observe(&c, &est_net, raw, low, true));
    assert_int_equal(c.skipped, 3);
    est_net.selfcal_corner_raw[0] = 0;
    est_net.selfcal_corner_raw[1] = 0;
    /* a model without a bias network learns nothing */
    ss_model_t no_net = est_net;
    no_net.selfcal_net = NULL;
    assert_false(ss_selfcal_observe(&c, &no_net, raw, out, true));
    assert_int_equal(c.updates, 1);
}

static void test_estimate_null_arguments(void **state)
{
    (void)state;
    ss_selfcal_t c;
    ss_selfcal_init(&c, &est_net, 0, false);
    const int32_t raw[7] = {0};
    int32_t out[4] = {7, 7, 7, 7};
    uint8_t st = 9;
    assert_int_equal(ss_selfcal_estimate(NULL, &est_net, raw, out, &st), -1);
    assert_int_equal(ss_selfcal_estimate(&c, NULL, raw, out, &st), -1);
    assert_int_equal(ss_selfcal_estimate(&c, &est_net, NULL, out, &st), -1);
    assert_int_equal(ss_selfcal_estimate(&c, &est_net, raw, NULL, &st), -1);
    assert_int_equal(ss_selfcal_estimate(&c, &est_net, raw, out, NULL), -1);
    assert_false(ss_selfcal_observe(NULL, &est_net, raw, out, true));
    assert_false(ss_selfcal_observe(&c, NULL, raw, out, true));
    assert_false(ss_selfcal_observe(&c, &est_net, NULL, out, true));
    assert_false(ss_selfcal_observe(&c, &est_net, raw, NULL, true));
    assert_int_equal(out[0], 7);
    assert_int_equal(st, 9);
    assert_int_equal(c.n, 0);
}

static void test_learnable_outside_the_corner_only(void **state)
{
    (void)state;
    ss_model_t m = ss_model_default;
    const int32_t in[2] = {1500, 12000}, low_x[2] = {1499, 12000}, low_y[2] = {1500, 11999},
                  both[2] = {1499, 11999};
    m.selfcal_corner_raw[0] = 0;
    m.selfcal_corner_raw[1] = 0;
    assert_true(ss_selfcal_learnable(&m, both)); /* no corner: every estimate teaches */
    m.selfcal_corner_raw[0] = 1500;
    m.selfcal_corner_raw[1] = 12000;
    assert_true(ss_selfcal_learnable(&m, in));
    assert_true(ss_selfcal_learnable(&m, low_x)); /* below one bound only */
    assert_true(ss_selfcal_learnable(&m, low_y));
    assert_false(ss_selfcal_learnable(&m, both));
    assert_false(ss_selfcal_learnable(NULL, in));
    assert_false(ss_selfcal_learnable(&m, NULL));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test_setup(test_init_states_and_clamp, nets_setup),
        cmocka_unit_test(test_bias_us_rounds_half_up),
        cmocka_unit_test(test_update_rounds_half_away_from_zero),
        cmocka_unit_test(test_update_caps_n_at_the_window_and_clamps),
        cmocka_unit_test(test_outliers_are_gated_and_a_moved_bias_reacquired),
        cmocka_unit_test(test_clipped_and_unusable_innovations_skipped),
        cmocka_unit_test_setup(test_frozen_and_unavailable_do_not_learn, nets_setup),
        cmocka_unit_test_setup(test_reset_and_set, nets_setup),
        cmocka_unit_test(test_the_correction_is_the_average_shrunk_towards_the_prior),
        cmocka_unit_test(test_a_deviation_within_the_deadband_is_not_applied),
        cmocka_unit_test(test_learnable_outside_the_corner_only),
        cmocka_unit_test(test_std_us),
        cmocka_unit_test(test_correct_saturates_at_int32),
        cmocka_unit_test_setup(test_estimate_is_infer_without_selfcal, nets_setup),
        cmocka_unit_test_setup(test_estimate_on_models_without_a_check, nets_setup),
        cmocka_unit_test_setup(test_constant_bias_is_learned, nets_setup),
        cmocka_unit_test_setup(test_observe_learns_only_from_usable_in_region_strides, nets_setup),
        cmocka_unit_test_setup(test_estimate_null_arguments, nets_setup),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
