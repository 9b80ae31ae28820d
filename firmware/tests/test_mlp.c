/* Fixed-point MLP: hand-computed layers, the kernels against an independent 128-bit reference
 * written from docs/fixedpoint.md, saturation, status bits, and ss_model_check's refusals. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>
#include <cmocka.h>

#include "model_default.h"
#include "ss_mlp.h"

__extension__ typedef __int128 i128; /* wide enough that no step of the reference can overflow */

/* ---- the reference: docs/fixedpoint.md read literally, in 128-bit arithmetic ---- */

static i128 ref_rshift_round(i128 v, unsigned s)
{
    return (v + ((i128)1 << (s - 1u))) >> s;
}

static i128 ref_sat(i128 v, i128 lo, i128 hi, int *sat)
{
    if (v < lo || v > hi) {
        *sat = 1;
        return v < lo ? lo : hi;
    }
    return v;
}

static void ref_infer(const ss_model_t *m, const int32_t *raw, int32_t out[4], uint8_t *status)
{
    int64_t a[SS_MLP_MAX_WIDTH], b[SS_MLP_MAX_WIDTH];
    int sat = 0;
    uint8_t st = 0;
    for (unsigned k = 0; k < m->layers[0].n_in; k++) {
        a[k] = 0;
        if (k < m->n_inputs) {
            if (raw[k] < m->in_min[k] || raw[k] > m->in_max[k]) {
                st |= 1u;
            }
            i128 v = ((i128)raw[k] - m->in_offset[k]) * m->in_mult[k];
            a[k] = (int64_t)ref_sat(ref_rshift_round(v, m->in_shift[k]), -32768, 32767, &sat);
        }
    }
    for (unsigned l = 0; l < m->n_layers; l++) {
        const ss_dense_t *L = &m->layers[l];
        for (unsigned o = 0; o < L->n_out; o++) {
            i128 acc = L->bias[o];
            for (unsigned i = 0; i < L->n_in; i++) {
                acc += (i128)L->weights[o * L->n_in + i] * a[i];
            }
            i128 y = ref_sat(ref_rshift_round(acc * L->mult, L->shift), -32768, 32767, &sat);
            if (L->relu && y < 0) {
                y = 0;
            }
            b[o] = (int64_t)y;
        }
        memcpy(a, b, sizeof a);
    }
    for (unsigned k = 0; k < m->layers[m->n_layers - 1].n_out; k++) {
        i128 v = ref_rshift_round((i128)a[k] * m->out_mult[k], m->out_shift[k]) + m->out_offset[k];
        v = (k % 2u == 0u) ? ref_sat(v, -32768, 32767, &sat) : ref_sat(v, 0, 65535, &sat);
        out[k] = (int32_t)v;
    }
    for (unsigned k = 0; m->state_check != 0u && k < 2u; k++) { /* the estimate's state range */
        if (out[k] < m->state_min[k] || out[k] > m->state_max[k]) {
            st |= 1u;
        }
    }
    *status = (uint8_t)(st | (sat ? 32u : 0u));
    if (m->check != NULL) { /* the consistency check: one output, its status bits dropped */
        int32_t r[4];
        uint8_t ignored;
        ref_infer(m->check, raw, r, &ignored);
        if (r[0] > m->check_limit_us || r[0] < -m->check_limit_us) {
            *status |= 0x80u;
        }
    }
}

static uint32_t lcg_state = 1u;
static uint32_t lcg(void)
{
    lcg_state = lcg_state * 1664525u + 1013904223u;
    return lcg_state;
}

/* ---- hand-computed layers ---- */

static void test_dense_by_hand(void **state)
{
    (void)state;
    /* mult 1, shift 1 halves each accumulator, rounding half up:
     * acc0 = 10 + 2*100 - 3*50 = 60 -> 30; acc1 = -5 + 100 + 50 = 145 -> 72.5 -> 73 */
    static const int16_t w[6] = {2, -3, 1, 1, -1, 1};
    static const int32_t bias[3] = {10, -5, 47};
    const ss_dense_t layer = {2, 3, w, bias, 1, 1, 0};
    _Alignas(4) const int16_t x[2] = {100, 50};
    int16_t y[3];
    assert_int_equal(ss_dense_q15_portable(&layer, x, y), 0);
    assert_int_equal(y[0], 30);
    assert_int_equal(y[1], 73);
    assert_int_equal(y[2], -1); /* acc = 47 - 100 + 50 = -3: -1.5 rounds half up to -1 */
    int16_t y2[3];
    assert_int_equal(ss_dense_q15(&layer, x, y2), 0);
    assert_memory_equal(y, y2, sizeof y);
}

static void test_dense_relu_after_saturation(void **state)
{
    (void)state;
    static const int16_t w[4] = {32767, 0, -32768, 0};
    static const int32_t bias[2] = {0, 0};
    const ss_dense_t relu = {2, 2, w, bias, 1, 1, 1};
    const ss_dense_t lin = {2, 2, w, bias, 1, 1, 0};
    _Alignas(4) const int16_t x[2] = {32767, 0};
    int16_t y[2];
    /* 32767 * 32767 / 2 far above int16: both rows saturate */
    assert_int_equal(ss_dense_q15(&lin, x, y), 2);
    assert_int_equal(y[0], 32767);
    assert_int_equal(y[1], -32768);
    assert_int_equal(ss_dense_q15(&relu, x, y), 2);
    assert_int_equal(y[0], 32767);
    assert_int_equal(y[1], 0);
}

static void test_dense_large_shift_and_mult(void **state)
{
    (void)state;
    /* acc = 3 * 1000 = 3000; 3000 * (2^31 - 1) / 2^40 = 5.859... -> 6 */
    static const int16_t w[2] = {3, 0};
    static const int32_t bias[1] = {0};
    const ss_dense_t layer = {2, 1, w, bias, INT32_MAX, 40, 0};
    _Alignas(4) const int16_t x[2] = {1000, -7};
    int16_t y[1];
    assert_int_equal(ss_dense_q15(&layer, x, y), 0);
    assert_int_equal(y[0], 6);
}

/* ---- kernels and the whole model against the reference ---- */

static void test_kernels_agree_with_reference_random(void **state)
{
    (void)state;
    static int16_t w[64 * 64];
    static int32_t bias[64];
    _Alignas(4) static int16_t x[64];
    int16_t y1[64], y2[64];
    for (int trial = 0; trial < 300; trial++) {
        const uint16_t n_in = (uint16_t)(2u + 2u * (lcg() % 32u));
        const uint16_t n_out = (uint16_t)(1u + lcg() % 64u); /* odd counts too */
        /* weights small enough for the overflow bound at any width */
        for (unsigned i = 0; i < (unsigned)n_in * n_out; i++) {
            w[i] = (int16_t)((int32_t)(lcg() % 1001u) - 500);
        }
        for (unsigned o = 0; o < n_out; o++) {
            bias[o] = (int32_t)(lcg() % 2000001u) - 1000000;
        }
        for (unsigned i = 0; i < n_in; i++) {
            x[i] = (int16_t)(uint16_t)lcg(); /* the full int16 range */
        }
        const ss_dense_t layer = {n_in,
                                  n_out,
                                  w,
                                  bias,
                                  (int32_t)(1u + lcg() % 2000000u),
                                  (uint8_t)(20u + lcg() % 20u),
                                  (uint8_t)(lcg() & 1u)};
        const uint32_t s1 = ss_dense_q15_portable(&layer, x, y1);
        const uint32_t s2 = ss_dense_q15(&layer, x, y2);
        assert_int_equal(s1, s2);
        assert_memory_equal(y1, y2, n_out * sizeof y1[0]);
        for (unsigned o = 0; o < n_out; o++) {
            i128 acc = bias[o];
            for (unsigned i = 0; i < n_in; i++) {
                acc += (i128)w[o * n_in + i] * x[i];
            }
            int sat = 0;
            i128 r = ref_sat(ref_rshift_round(acc * layer.mult, layer.shift), -32768, 32767, &sat);
            if (layer.relu && r < 0) {
                r = 0;
            }
            assert_int_equal(y1[o], (int64_t)r);
        }
    }
}

static const int32_t k_edge_values[] = {INT32_MIN, INT32_MIN + 1, -1000000,      -1,       0,
                                        1,         7000,          10000,         16000,    200000,
                                        600000,    1000000,       INT32_MAX - 1, INT32_MAX};

static void test_default_model_matches_reference(void **state)
{
    (void)state;
    const ss_model_t *m = &ss_model_default;
    assert_int_equal(ss_model_check(m), SS_MODEL_OK);
    int seen_sat = 0, seen_oor = 0, seen_clean = 0;
    for (int n = 0; n < 20000; n++) {
        int32_t raw[7];
        for (unsigned k = 0; k < 7; k++) {
            const uint32_t r = lcg();
            if (n % 10 == 9) { /* edge cases: extremes of int32 and the region bounds */
                raw[k] = k_edge_values[r % (sizeof k_edge_values / sizeof k_edge_values[0])];
            } else { /* around and beyond the trained region */
                const int64_t span = (int64_t)m->in_max[k] - m->in_min[k];
                raw[k] =
                    (int32_t)(m->in_min[k] - span / 4 + (int64_t)(r % (uint32_t)(span * 3 / 2)));
            }
        }
        int32_t out[4], ref[4];
        uint8_t st = 0xFF, ref_st = 0;
        assert_int_equal(ss_mlp_infer(m, raw, out, &st), 0);
        ref_infer(m, raw, ref, &ref_st);
        assert_memory_equal(out, ref, sizeof out);
        assert_int_equal(st, ref_st);
        seen_sat |= (st & SS_MLP_STATUS_SATURATED) != 0;
        seen_oor |= (st & SS_MLP_STATUS_OUT_OF_REGION) != 0;
        seen_clean |= st == 0;
    }
    /* the vectors did exercise every status case */
    assert_true(seen_sat);
    assert_true(seen_oor);
    assert_true(seen_clean);
}

/* ---- status bits on a tiny model ---- */

static int16_t tiny_w[2][16];
static int32_t tiny_b[2][8];
static ss_dense_t tiny_layers[2];
static ss_model_t tiny;

static int tiny_setup(void **state)
{
    (void)state;
    /* identity-like: 4 inputs -> 4 (x_q copied), -> 4 outputs copied */
    memset(tiny_w, 0, sizeof tiny_w);
    memset(tiny_b, 0, sizeof tiny_b);
    for (unsigned o = 0; o < 4; o++) {
        tiny_w[0][o * 4 + o] = 2;
        tiny_w[1][o * 4 + o] = 2;
    }
    tiny_layers[0] = (ss_dense_t){4, 4, tiny_w[0], tiny_b[0], 1, 1, 1};
    tiny_layers[1] = (ss_dense_t){4, 4, tiny_w[1], tiny_b[1], 1, 1, 0};
    memset(&tiny, 0, sizeof tiny);
    tiny.model_id = 1;
    tiny.n_inputs = 4;
    tiny.n_layers = 2;
    tiny.layers = tiny_layers;
    for (unsigned k = 0; k < 8; k++) {
        tiny.in_mult[k] = 1;
        tiny.in_shift[k] = 1;
        tiny.in_min[k] = 0;
        tiny.in_max[k] = 1000;
    }
    for (unsigned k = 0; k < 4; k++) {
        tiny.out_mult[k] = 2;
        tiny.out_shift[k] = 1;
    }
    return 0;
}

static void test_tiny_model_by_hand(void **state)
{
    (void)state;
    assert_int_equal(ss_model_check(&tiny), SS_MODEL_OK);
    const int32_t raw[4] = {100, 200, 300, 401};
    int32_t out[4];
    uint8_t st = 0xFF;
    assert_int_equal(ss_mlp_infer(&tiny, raw, out, &st), 0);
    /* x = raw / 2 rounded half up = 50, 100, 150, 201 (200.5 -> 201); the layers copy */
    assert_int_equal(out[0], 50);
    assert_int_equal(out[1], 100);
    assert_int_equal(out[2], 150);
    assert_int_equal(out[3], 201);
    assert_int_equal(st, 0);
}

static void test_out_of_region_still_estimates(void **state)
{
    (void)state;
    const int32_t raw[4] = {100, 1001, 300, 400};
    int32_t out[4];
    uint8_t st = 0;
    ss_mlp_infer(&tiny, raw, out, &st);
    assert_int_equal(st, SS_MLP_STATUS_OUT_OF_REGION);
    assert_int_equal(out[1], 501); /* 1001 / 2 = 500.5 -> 501 */
}

static void test_estimate_outside_the_state_range_is_out_of_region(void **state)
{
    (void)state;
    tiny.state_check = 1u; /* outputs 0 and 1 (50 and 100 below) must lie in [40, 60] x [90, 100] */
    tiny.state_min[0] = 40;
    tiny.state_max[0] = 60;
    tiny.state_min[1] = 90;
    tiny.state_max[1] = 100;
    assert_int_equal(ss_model_check(&tiny), SS_MODEL_OK);
    int32_t raw[4] = {100, 200, 300, 400};
    int32_t out[4];
    uint8_t st = 0xFF;
    ss_mlp_infer(&tiny, raw, out, &st);
    assert_int_equal(st, 0); /* 50 and 100: on the edges, inside */
    raw[1] = 202;            /* y 101 */
    ss_mlp_infer(&tiny, raw, out, &st);
    assert_int_equal(out[1], 101);
    assert_int_equal(st, SS_MLP_STATUS_OUT_OF_REGION);
    raw[1] = 200;
    raw[0] = 78; /* xdot 39 */
    ss_mlp_infer(&tiny, raw, out, &st);
    assert_int_equal(out[0], 39);
    assert_int_equal(st, SS_MLP_STATUS_OUT_OF_REGION);
    raw[0] = 100;
    raw[2] = 1000; /* the prediction (outputs 2 and 3) is not checked */
    ss_mlp_infer(&tiny, raw, out, &st);
    assert_int_equal(out[2], 500);
    assert_int_equal(st, 0);
    tiny.state_check = 0u; /* no check: the same estimate passes */
    raw[1] = 202;
    ss_mlp_infer(&tiny, raw, out, &st);
    assert_int_equal(st, 0);
}

static void test_output_clamp_sets_saturated(void **state)
{
    (void)state;
    tiny.out_offset[1] = -1000; /* Y below 0 -> clamped to 0 */
    tiny.out_offset[0] = 40000; /* Xdot above 32767 */
    const int32_t raw[4] = {100, 200, 300, 400};
    int32_t out[4];
    uint8_t st = 0;
    ss_mlp_infer(&tiny, raw, out, &st);
    assert_int_equal(out[0], 32767);
    assert_int_equal(out[1], 0);
    assert_int_equal(out[2], 150);
    assert_int_equal(st, SS_MLP_STATUS_SATURATED);
}

static void test_input_saturation_sets_saturated(void **state)
{
    (void)state;
    tiny.in_max[0] = INT32_MAX; /* in region, but x_q = 50000 saturates */
    const int32_t raw[4] = {100000, 200, 300, 400};
    int32_t out[4];
    uint8_t st = 0;
    ss_mlp_infer(&tiny, raw, out, &st);
    assert_int_equal(out[0], 32767);
    assert_int_equal(st, SS_MLP_STATUS_SATURATED);
}

static void test_extreme_inputs_do_not_overflow(void **state)
{
    (void)state;
    /* (raw - offset) * mult spans nearly 2^63: the rounding must not overflow (UBSan watches) */
    tiny.in_offset[0] = INT32_MIN;
    tiny.in_mult[0] = INT32_MAX;
    tiny.in_shift[0] = 62;
    tiny.in_offset[1] = INT32_MAX;
    tiny.in_mult[1] = INT32_MIN;
    tiny.in_shift[1] = 1;
    const int32_t raw[4] = {INT32_MAX, INT32_MIN, 0, 0};
    int32_t out[4], ref[4];
    uint8_t st = 0, ref_st = 0;
    ss_mlp_infer(&tiny, raw, out, &st);
    ref_infer(&tiny, raw, ref, &ref_st);
    assert_memory_equal(out, ref, sizeof out);
    assert_int_equal(st, ref_st);
    assert_int_equal(out[0], 2); /* (2^32 - 1)(2^31 - 1) / 2^62 = 1.99... -> 2 */
}

static void test_infer_null_arguments(void **state)
{
    (void)state;
    int32_t raw[4] = {0}, out[4] = {7, 7, 7, 7};
    uint8_t st = 9;
    assert_int_equal(ss_mlp_infer(NULL, raw, out, &st), -1);
    assert_int_equal(ss_mlp_infer(&tiny, NULL, out, &st), -1);
    assert_int_equal(ss_mlp_infer(&tiny, raw, out, NULL), -1);
    assert_int_equal(out[0], 7);
    assert_int_equal(st, 9);
}

/* ---- ss_model_check ---- */

static void test_check_rejects_bad_descriptors(void **state)
{
    (void)state;
    ss_model_t m;
    ss_dense_t l[2];
    static int16_t big_w[66 * 2];
#define RESET()                                                                                    \
    do {                                                                                           \
        tiny_setup(NULL);                                                                          \
        memcpy(l, tiny_layers, sizeof l);                                                          \
        m = tiny;                                                                                  \
        m.layers = l;                                                                              \
    } while (0)

    RESET();
    assert_int_equal(ss_model_check(&m), SS_MODEL_OK);
    assert_int_equal(ss_model_check(NULL), SS_MODEL_ERR_NULL);
    RESET();
    m.layers = NULL;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_NULL);
    RESET();
    l[1].weights = NULL;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_NULL);
    RESET();
    l[0].bias = NULL;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_NULL);
    RESET();
    m.n_inputs = 5;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_N_INPUTS);
    RESET();
    m.n_inputs = 7; /* the first layer has only 4 inputs */
    m.in_shift[4] = m.in_shift[5] = m.in_shift[6] = 1;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_N_INPUTS);
    RESET();
    m.n_layers = 0;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_N_LAYERS);
    RESET();
    m.n_layers = SS_MLP_MAX_LAYERS + 1;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_N_LAYERS);
    RESET();
    l[0].n_out = 0;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_WIDTH);
    RESET();
    l[0].n_in = SS_MLP_MAX_WIDTH + 2;
    l[0].weights = big_w;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_WIDTH);
    RESET();
    l[1].n_in = 3;
    l[0].n_out = 3;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_ODD_N_IN);
    RESET();
    l[1].n_in = 2;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_CHAIN);
    RESET();
    l[1].n_out = 3;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_N_OUTPUTS);
    RESET();
    l[0].mult = 0;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_REQUANT);
    RESET();
    l[0].shift = 0;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_REQUANT);
    RESET();
    l[0].shift = 63;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_REQUANT);
    RESET();
    l[0].relu = 2;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_REQUANT);
    RESET();
    l[1].relu = 1;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_LAST_RELU);
    RESET();
    m.in_shift[2] = 0;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_IN_SCALING);
    RESET();
    m.in_min[0] = 5;
    m.in_max[0] = 4;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_IN_SCALING);
    RESET();
    m.out_shift[3] = 63;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_OUT_SCALING);
    RESET();
    m.state_check = 2u;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_STATE_RANGE);
    RESET();
    m.state_check = 1u;
    m.state_min[1] = 5;
    m.state_max[1] = 4;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_STATE_RANGE);
    RESET();
    m.state_check = 1u;
    m.state_max[0] = m.state_max[1] = 10;
    assert_int_equal(ss_model_check(&m), SS_MODEL_OK);
#undef RESET
}

/* A switch-noise network: SS_MLP_PAIR_INPUTS inputs, one output, nothing under it, and a model
 * with a learned limit (a floor) and a scale to teach it with. */
static const int16_t k_noise_w[SS_MLP_INPUT_SLOTS] = {0};
static const int32_t k_noise_b[1] = {0};
static const ss_dense_t k_noise_layer[1] = {
    {SS_MLP_INPUT_SLOTS, 1u, k_noise_w, k_noise_b, 1073741824, 31u, 0u}};

static ss_model_t noise_net(void)
{
    ss_model_t n;
    memset(&n, 0, sizeof n);
    n.n_inputs = SS_MLP_PAIR_INPUTS;
    n.n_layers = 1u;
    n.layers = k_noise_layer;
    for (unsigned k = 0; k < SS_MLP_INPUT_SLOTS; k++) {
        n.in_mult[k] = 1;
        n.in_shift[k] = 1u;
        n.in_min[k] = INT32_MIN;
        n.in_max[k] = INT32_MAX;
    }
    n.out_mult[0] = 1;
    n.out_shift[0] = 1u;
    return n;
}

static void test_check_noise_fields(void **state)
{
    (void)state;
    ss_model_t m = ss_model_default;
    m.noise_net = NULL;
    m.noise_scale_q16 = 0u;
    m.innovation_limit_raw = 800;
    m.innovation_floor_raw = 60;
    m.innovation_gain_q8 = 1280u;
    m.innovation_rate_shift = 1u;
    assert_int_equal(ss_model_check(&m), SS_MODEL_OK);
    m.noise_scale_q16 = 5u; /* a scale without the network */
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_NOISE);
    ss_model_t n = noise_net();
    m.noise_net = &n;
    assert_int_equal(ss_model_check(&m), SS_MODEL_OK);
    m.noise_scale_q16 = 0u;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_NOISE);
    m.noise_scale_q16 = (uint32_t)INT32_MAX + 1u;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_NOISE);
    m.noise_scale_q16 = (uint32_t)INT32_MAX;
    assert_int_equal(ss_model_check(&m), SS_MODEL_OK);
    m.innovation_floor_raw = 0; /* nothing learned: nothing to teach */
    m.innovation_gain_q8 = 0u;
    m.innovation_rate_shift = 0u;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_NOISE);
    m.innovation_floor_raw = 60;
    m.innovation_gain_q8 = 1280u;
    m.innovation_rate_shift = 1u;
    n.n_inputs = SS_MLP_MAX_INPUTS; /* the pair's 11 inputs, no other */
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_NOISE);
    n = noise_net();
    n.noise_net = &n; /* nested */
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_NOISE);
    n = noise_net();
    n.in_shift[10] = 0u; /* its own fields are checked too */
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_IN_SCALING);
    /* an estimator or check of 11 inputs is no model the engine runs */
    ss_model_t est = ss_model_default;
    est.n_inputs = SS_MLP_PAIR_INPUTS;
    assert_int_equal(ss_model_check(&est), SS_MODEL_ERR_N_INPUTS);
    ss_model_t check = *ss_model_default.check;
    m = ss_model_default;
    n = noise_net();
    check = n;
    m.check = &check;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_CHECK);
}

static void test_check_selfcal_fields(void **state)
{
    (void)state;
    ss_model_t m = ss_model_default;
    assert_non_null(m.check);
    ss_model_t with_state = *m.check;
    with_state.state_check = 1u; /* a one-output network has no apex estimate to check */
    m.check = &with_state;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_STATE_RANGE);
    m.check = ss_model_default.check;
    m.selfcal_net = m.check; /* any 7-input, 1-output network, whatever the linked model has */
    m.selfcal_window = 0;
    m.selfcal_clip_us = -5; /* unused at window 0 */
    m.selfcal_noise_us = INT32_MIN;
    assert_int_equal(ss_model_check(&m), SS_MODEL_OK);
    m.selfcal_window = 1;
    m.selfcal_clip_us = 1;
    m.selfcal_noise_us = 0;
    assert_int_equal(ss_model_check(&m), SS_MODEL_OK);
    m.selfcal_window = SS_MODEL_SELFCAL_MAX_WINDOW;
    m.selfcal_clip_us = 32767;
    m.selfcal_noise_us = 32767;
    assert_int_equal(ss_model_check(&m), SS_MODEL_OK);
    m.selfcal_window = SS_MODEL_SELFCAL_MAX_WINDOW + 1u;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_SELFCAL);
    m.selfcal_window = 16;
    m.selfcal_clip_us = 0;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_SELFCAL);
    m.selfcal_clip_us = 32768;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_SELFCAL);
    m.selfcal_clip_us = 500;
    m.selfcal_noise_us = -1;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_SELFCAL);
    m.selfcal_noise_us = 32768;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_SELFCAL);
    m.selfcal_noise_us = 300;
    assert_int_equal(ss_model_check(&m), SS_MODEL_OK);
    m.selfcal_deadband_us = -1;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_SELFCAL);
    m.selfcal_deadband_us = 32768;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_SELFCAL);
    m.selfcal_deadband_us = 32767;
    assert_int_equal(ss_model_check(&m), SS_MODEL_OK);
    m.selfcal_deadband_us = 0;
    /* the learn corner: off, or inside the outputs' raw range on both axes */
    const int32_t corners[][3] = {{0, 0, 1},  {1, 1, 1},     {32767, 65535, 1},
                                  {0, 5, 0},  {5, 0, 0},     {-1, 5, 0},
                                  {5, -1, 0}, {32768, 5, 0}, {5, 65536, 0}};
    for (size_t k = 0; k < sizeof corners / sizeof corners[0]; k++) {
        m.selfcal_corner_raw[0] = corners[k][0];
        m.selfcal_corner_raw[1] = corners[k][1];
        assert_int_equal(ss_model_check(&m), corners[k][2] ? SS_MODEL_OK : SS_MODEL_ERR_SELFCAL);
    }
    m.selfcal_corner_raw[0] = 0;
    m.selfcal_corner_raw[1] = 0;
    /* the bias network is what the filter needs; the check is not */
    const ss_model_t *net = m.selfcal_net;
    m.check = NULL;
    assert_int_equal(ss_model_check(&m), SS_MODEL_OK);
    m.selfcal_net = NULL;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_SELFCAL);
    /* the bias network: 7 inputs, one output, nothing under it */
    ss_model_t bad = *net;
    bad.selfcal_window = 4;
    bad.selfcal_clip_us = 100;
    bad.selfcal_net = net;
    m.selfcal_net = &bad;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_SELFCAL);
    bad = *net;
    bad.n_inputs = 4;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_SELFCAL);
    m.selfcal_net = &ss_model_default; /* four outputs, and a check under it */
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_SELFCAL);
    /* nor does the check self-calibrate */
    ss_model_t check = *ss_model_default.check;
    check.selfcal_window = 4;
    check.selfcal_clip_us = 100;
    check.selfcal_net = net;
    m = ss_model_default;
    m.selfcal_window = 0;
    m.check = &check;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_CHECK);
    assert_string_equal(ss_model_status_str(SS_MODEL_ERR_SELFCAL),
                        "selfcal_window without a selfcal_net or above 1024, clip or noise out of "
                        "range, or a selfcal_net not 7 inputs or nested");
}

/* One network without its check: the estimate of ss_mlp_infer minus INCONSISTENT, and a check
 * model's single output, the residual ss_mlp_infer compares with the limit. */
static void test_infer_network(void **state)
{
    (void)state;
    const ss_model_t *m = &ss_model_default;
    int seen_inconsistent = 0;
    for (int n = 0; n < 2000; n++) {
        int32_t raw[7];
        for (unsigned k = 0; k < 7; k++) {
            const int64_t span = (int64_t)m->in_max[k] - m->in_min[k];
            const int64_t off = (int64_t)(lcg() % (uint32_t)(span * 3 / 2));
            raw[k] = (int32_t)(m->in_min[k] - span / 4 + off);
        }
        int32_t out[4], net[4] = {0, 0, 0, 0}, ref[4];
        uint8_t st = 0, net_st = 0xFF, ref_st = 0;
        ss_mlp_infer(m, raw, out, &st);
        assert_int_equal(ss_mlp_infer_network(m, raw, net, &net_st), 0);
        assert_memory_equal(out, net, sizeof out);
        assert_int_equal(net_st, st & (uint8_t)~SS_MLP_STATUS_INCONSISTENT);
        int32_t residual[2] = {0, 12345};
        uint8_t check_st = 0xFF;
        assert_int_equal(ss_mlp_infer_network(m->check, raw, residual, &check_st), 0);
        assert_int_equal(residual[1], 12345); /* one output only */
        assert_true(residual[0] >= -32768 && residual[0] <= 32767);
        ref_infer(m->check, raw, ref, &ref_st);
        assert_int_equal(residual[0], ref[0]);
        assert_int_equal(check_st, ref_st);
        const int fires = residual[0] > m->check_limit_us || residual[0] < -m->check_limit_us;
        assert_int_equal((st & SS_MLP_STATUS_INCONSISTENT) != 0, fires);
        seen_inconsistent |= fires;
    }
    assert_true(seen_inconsistent);
    int32_t out[4] = {7, 7, 7, 7};
    uint8_t st = 9;
    const int32_t raw[7] = {0};
    assert_int_equal(ss_mlp_infer_network(NULL, raw, out, &st), -1);
    assert_int_equal(ss_mlp_infer_network(m, NULL, out, &st), -1);
    assert_int_equal(ss_mlp_infer_network(m, raw, NULL, &st), -1);
    assert_int_equal(ss_mlp_infer_network(m, raw, out, NULL), -1);
    assert_int_equal(out[0], 7);
    assert_int_equal(st, 9);
}

/* The two-window limit: an estimator's field, never negative, never on a network under it. */
static void test_check_innovation_limit(void **state)
{
    (void)state;
    tiny_setup(NULL);
    ss_model_t m = tiny;
    assert_int_equal(m.innovation_limit_raw, 0); /* zero-initialised: no check */
    assert_int_equal(ss_model_check(&m), SS_MODEL_OK);
    m.innovation_limit_raw = 1;
    assert_int_equal(ss_model_check(&m), SS_MODEL_OK);
    m.innovation_limit_raw = INT32_MAX;
    assert_int_equal(ss_model_check(&m), SS_MODEL_OK);
    m.innovation_limit_raw = -1;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_INNOVATION);
    m.innovation_limit_raw = INT32_MIN;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_INNOVATION);

    /* on the committed estimator; its check and self-calibration network may not have one */
    m = ss_model_default;
    m.innovation_limit_raw = 200;
    assert_int_equal(ss_model_check(&m), SS_MODEL_OK);
    assert_non_null(ss_model_default.check);
    ss_model_t sub = *ss_model_default.check;
    sub.innovation_limit_raw = 200;
    m.check = &sub;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_INNOVATION);
    m.check = ss_model_default.check;
    m.selfcal_net = &sub; /* window 0: the network is still checked */
    m.selfcal_window = 0;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_INNOVATION);
    sub.innovation_limit_raw = 0;
    assert_int_equal(ss_model_check(&m), SS_MODEL_OK);
    assert_string_equal(ss_model_status_str(SS_MODEL_ERR_INNOVATION),
                        "innovation_limit_raw negative, or set on a network without 4 outputs; or "
                        "innovation_floor_raw outside 0..innovation_limit_raw, set with a limit "
                        "above 2^19, with gain outside 256..4096 or rate shift outside 1..8, or 0 "
                        "with a gain or rate shift");
}

/* The learned limit's fields: none without a floor; with one, floor 1..limit, the limit at most
 * SS_MODEL_INNOVATION_LEARN_MAX_RAW, gain 256..4096, rate shift 1..8; never under a model. */
static void test_check_innovation_learning(void **state)
{
    (void)state;
    tiny_setup(NULL);
    ss_model_t m = tiny;
    assert_int_equal(m.innovation_floor_raw, 0); /* zero-initialised: the fixed limit */
    assert_int_equal(m.innovation_gain_q8, 0);
    assert_int_equal(m.innovation_rate_shift, 0);
    m.innovation_limit_raw = 778;
    m.innovation_floor_raw = 61;
    m.innovation_gain_q8 = 1024;
    m.innovation_rate_shift = 2;
    assert_int_equal(ss_model_check(&m), SS_MODEL_OK);
    const ss_model_t good = m;

    /* each bound, just inside and just outside */
    static const struct {
        int32_t limit, floor_raw;
        uint16_t gain;
        uint8_t shift;
        ss_model_status_t want;
    } cases[] = {
        {778, 1, 1024, 2, SS_MODEL_OK},
        {778, 778, 1024, 2, SS_MODEL_OK},
        {778, 779, 1024, 2, SS_MODEL_ERR_INNOVATION}, /* floor above the limit */
        {778, -1, 1024, 2, SS_MODEL_ERR_INNOVATION},
        {778, INT32_MIN, 0, 0, SS_MODEL_ERR_INNOVATION},
        {0, 1, 1024, 2, SS_MODEL_ERR_INNOVATION}, /* a floor without a limit */
        {SS_MODEL_INNOVATION_LEARN_MAX_RAW, 1, 256, 2, SS_MODEL_OK},
        {SS_MODEL_INNOVATION_LEARN_MAX_RAW + 1, 1, 256, 2, SS_MODEL_ERR_INNOVATION},
        {INT32_MAX, 1, 1024, 2, SS_MODEL_ERR_INNOVATION},
        {INT32_MAX, 0, 0, 0, SS_MODEL_OK}, /* without a floor any limit */
        {778, 61, 256, 2, SS_MODEL_OK},
        {778, 61, 255, 2, SS_MODEL_ERR_INNOVATION},
        {778, 61, 0, 2, SS_MODEL_ERR_INNOVATION},
        {778, 61, 4096, 2, SS_MODEL_OK},
        {778, 61, 4097, 2, SS_MODEL_ERR_INNOVATION},
        {778, 61, UINT16_MAX, 2, SS_MODEL_ERR_INNOVATION},
        {778, 61, 1024, 1, SS_MODEL_OK},
        {778, 61, 1024, 0, SS_MODEL_ERR_INNOVATION},
        {778, 61, 1024, 8, SS_MODEL_OK},
        {778, 61, 1024, 9, SS_MODEL_ERR_INNOVATION},
        {778, 61, 1024, UINT8_MAX, SS_MODEL_ERR_INNOVATION},
        {778, 0, 1024, 0, SS_MODEL_ERR_INNOVATION}, /* no floor: no gain, no rate */
        {778, 0, 0, 2, SS_MODEL_ERR_INNOVATION},
        {778, 0, 1, 0, SS_MODEL_ERR_INNOVATION},
        {0, 0, 0, 1, SS_MODEL_ERR_INNOVATION},
        {778, 0, 0, 0, SS_MODEL_OK},
        {0, 0, 0, 0, SS_MODEL_OK},
    };
    for (unsigned k = 0; k < sizeof cases / sizeof cases[0]; k++) {
        m = good;
        m.innovation_limit_raw = cases[k].limit;
        m.innovation_floor_raw = cases[k].floor_raw;
        m.innovation_gain_q8 = cases[k].gain;
        m.innovation_rate_shift = cases[k].shift;
        if (ss_model_check(&m) != cases[k].want) {
            fail_msg("case %u: %d, want %d", k, (int)ss_model_check(&m), (int)cases[k].want);
        }
    }

    /* on the committed estimator; its check and self-calibration network may not learn */
    m = ss_model_default;
    m.innovation_limit_raw = 778;
    m.innovation_floor_raw = 61;
    m.innovation_gain_q8 = 1024;
    m.innovation_rate_shift = 2;
    assert_int_equal(ss_model_check(&m), SS_MODEL_OK);
    assert_non_null(ss_model_default.check);
    ss_model_t sub = *ss_model_default.check;
    for (unsigned field = 0; field < 4u; field++) {
        sub = *ss_model_default.check;
        assert_int_equal(sub.innovation_limit_raw, 0);
        switch (field) {
        case 0: sub.innovation_floor_raw = 61; break;
        case 1: sub.innovation_gain_q8 = 1024; break;
        case 2: sub.innovation_rate_shift = 2; break;
        default:
            sub.innovation_limit_raw = 778;
            sub.innovation_floor_raw = 61;
            sub.innovation_gain_q8 = 1024;
            sub.innovation_rate_shift = 2;
            break;
        }
        m.check = &sub;
        m.selfcal_net = ss_model_default.selfcal_net;
        assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_INNOVATION);
        m.check = ss_model_default.check;
        m.selfcal_net = &sub; /* window 0: the network is still checked */
        m.selfcal_window = 0;
        assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_INNOVATION);
        m.selfcal_window = ss_model_default.selfcal_window;
        m.selfcal_net = ss_model_default.selfcal_net;
    }
    assert_int_equal(ss_model_check(&m), SS_MODEL_OK);
}

static void test_check_overflow_bound_exact(void **state)
{
    (void)state;
    /* one row: 32768 * (32767 + 32768) = 2^31 - 32768, so |b| may be at most 32767 */
    static const int16_t w[16] = {32767, -32768, 0, 0}; /* row 0; rows 1..3 zero */
    static int32_t b[4] = {32767, 0, 0, 0};
    static const int16_t w2[16] = {0};
    static const int32_t b2[4] = {0};
    const ss_dense_t l[2] = {{4, 4, w, b, 1, 1, 1}, {4, 4, w2, b2, 1, 1, 0}};
    ss_model_t m = tiny;
    m.layers = l;
    assert_int_equal(ss_model_check(&m), SS_MODEL_OK);
    b[0] = 32768;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_OVERFLOW);
    b[0] = -32769;
    assert_int_equal(ss_model_check(&m), SS_MODEL_ERR_OVERFLOW);
    b[0] = -32767;
    assert_int_equal(ss_model_check(&m), SS_MODEL_OK);
}

static void test_status_strings(void **state)
{
    (void)state;
    assert_string_equal(ss_model_status_str(SS_MODEL_OK), "ok");
    assert_string_equal(ss_model_status_str(SS_MODEL_ERR_OVERFLOW),
                        "a row can overflow the int32 accumulator");
}

static void test_macs(void **state)
{
    (void)state;
    /* the sum over every layer of the model and of its consistency check, padding included */
    uint32_t want = 0;
    for (const ss_model_t *m = &ss_model_default; m != NULL; m = m->check) {
        for (uint8_t l = 0; l < m->n_layers; l++) {
            want += (uint32_t)m->layers[l].n_in * m->layers[l].n_out;
        }
    }
    assert_int_equal(ss_mlp_macs(&ss_model_default), want);
    if (ss_model_default.check != NULL) {
        ss_model_t plain = ss_model_default;
        plain.check = NULL;
        assert_int_equal(ss_mlp_macs(&plain) + ss_mlp_macs(ss_model_default.check), want);
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_dense_by_hand),
        cmocka_unit_test(test_dense_relu_after_saturation),
        cmocka_unit_test(test_dense_large_shift_and_mult),
        cmocka_unit_test(test_kernels_agree_with_reference_random),
        cmocka_unit_test(test_default_model_matches_reference),
        cmocka_unit_test_setup(test_tiny_model_by_hand, tiny_setup),
        cmocka_unit_test_setup(test_out_of_region_still_estimates, tiny_setup),
        cmocka_unit_test_setup(test_estimate_outside_the_state_range_is_out_of_region, tiny_setup),
        cmocka_unit_test_setup(test_output_clamp_sets_saturated, tiny_setup),
        cmocka_unit_test_setup(test_input_saturation_sets_saturated, tiny_setup),
        cmocka_unit_test_setup(test_extreme_inputs_do_not_overflow, tiny_setup),
        cmocka_unit_test_setup(test_infer_null_arguments, tiny_setup),
        cmocka_unit_test(test_check_rejects_bad_descriptors),
        cmocka_unit_test(test_check_selfcal_fields),
        cmocka_unit_test(test_check_noise_fields),
        cmocka_unit_test(test_infer_network),
        cmocka_unit_test(test_check_innovation_limit),
        cmocka_unit_test(test_check_innovation_learning),
        cmocka_unit_test_setup(test_check_overflow_bound_exact, tiny_setup),
        cmocka_unit_test(test_status_strings),
        cmocka_unit_test(test_macs),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
