/* Fixed-point MLP engine: docs/fixedpoint.md, to the bit. */
#include "ss_mlp.h"

#include <stdbool.h>
#include <stddef.h>
#include <string.h>

#if defined(__ARM_FEATURE_DSP) && !defined(SS_MLP_PORTABLE)
#include <arm_acle.h>
#define SS_MLP_USE_DSP 1
#else
#define SS_MLP_USE_DSP 0
#endif

/* rshift_round(v, s) = (v + 2^(s-1)) >> s with an arithmetic (floor) shift, 1 <= s <= 62.
 * Only for |v| <= 2^62, where the rounding add cannot overflow (layer requantization, outputs). */
static inline int64_t rshift_round(int64_t v, uint8_t s)
{
    return (v + ((int64_t)1 << (s - 1u))) >> s;
}

/* The same value for every int64 v: floor(v / 2^s) plus the bit just below the cut, so there is
 * no rounding add to overflow. The input conversion needs it: (raw - offset) * mult spans 2^63. */
static inline int64_t rshift_round_wide(int64_t v, uint8_t s)
{
    return (v >> s) + ((v >> (s - 1u)) & 1);
}

static inline int16_t sat16(int64_t v, uint32_t *n_sat)
{
    if (v > INT16_MAX) {
        (*n_sat)++;
        return INT16_MAX;
    }
    if (v < INT16_MIN) {
        (*n_sat)++;
        return INT16_MIN;
    }
    return (int16_t)v;
}

/* sat16 of an int32 (GCC emits SSAT for the clamp on the M4). */
static inline int16_t sat16_32(int32_t v, uint32_t *n_sat)
{
    const int32_t s = v > INT16_MAX ? INT16_MAX : (v < INT16_MIN ? INT16_MIN : v);
    if (s != v) {
        (*n_sat)++;
    }
    return (int16_t)s;
}

/* The rounding term 2^(shift-1) of a layer, computed once per layer, not per row. */
static inline int64_t round_term(uint8_t shift)
{
    return (int64_t)1 << (shift - 1u);
}

/* CMSIS-NN style requantization (arm_nn_requantize's role): acc * mult / 2^shift, rounded half
 * up, saturated to int16, then the optional ReLU. |acc * mult| < 2^62, so adding the rounding
 * term cannot overflow. For shift >= 32 only the high word is shifted (on the M4: SMLAL, then
 * one ASR): floor(floor(v / 2^32) / 2^(shift-32)) = floor(v / 2^shift), the same bits. */
static inline int16_t requantize(int32_t acc, int32_t mult, uint8_t shift, int64_t round,
                                 uint8_t relu, uint32_t *n_sat)
{
    const int64_t v = (int64_t)acc * mult + round;
    int16_t y;
    if (shift >= 32u) {
        y = sat16_32((int32_t)(v >> 32) >> (shift - 32u), n_sat);
    } else {
        y = sat16(v >> shift, n_sat);
    }
    if (relu != 0u && y < 0) {
        y = 0;
    }
    return y;
}

static inline uint32_t dense_portable(const ss_dense_t *layer, const int16_t *x, int16_t *y)
{
    const uint16_t n_in = layer->n_in;
    const int32_t mult = layer->mult;
    const uint8_t shift = layer->shift, relu = layer->relu;
    const int64_t round = round_term(shift);
    uint32_t n_sat = 0;
    for (uint16_t o = 0; o < layer->n_out; o++) {
        const int16_t *w = layer->weights + (size_t)o * n_in;
        int32_t acc = layer->bias[o];
        for (uint16_t i = 0; i < n_in; i++) {
            acc += (int32_t)w[i] * x[i];
        }
        y[o] = requantize(acc, mult, shift, round, relu, &n_sat);
    }
    return n_sat;
}

uint32_t ss_dense_q15_portable(const ss_dense_t *layer, const int16_t *x, int16_t *y)
{
    return dense_portable(layer, x, y);
}

#if SS_MLP_USE_DSP
/* Four int16 as two words from a word-aligned pointer: one post-indexed LDRD. Written out
 * because GCC splits a 4-byte-aligned 8-byte memcpy into two LDRs. The "m" operand tells the
 * compiler which memory the load reads. */
static inline void next_quad(const int16_t **p, int32_t *lo, int32_t *hi)
{
    const int16_t *q = *p;
    int32_t a, b;
    __asm__("ldrd %0, %1, [%2], #8" : "=r"(a), "=r"(b), "+r"(q) : "m"(*(const int16_t(*)[4])q));
    *lo = a;
    *hi = b;
    *p = q;
}

/* Two int16 as one word from a word-aligned pointer (the n_in % 8 tail). */
static inline int32_t next_pair(const int16_t **p)
{
    int32_t v;
    memcpy(&v, __builtin_assume_aligned(*p, 4), sizeof v);
    *p += 2;
    return v;
}

/* requantize() for shift >= 32, branch-free: SMLAL into the rounding term, ASR of the high word
 * (floor(floor(v / 2^32) / 2^(shift-32)) = floor(v / 2^shift)), SSAT, then the ReLU as a floor
 * (0 with ReLU, -32768 without). Same bits as requantize(). */
static inline int16_t requantize_hi(int32_t acc, int32_t mult, int64_t round, uint32_t sh,
                                    int32_t floor, uint32_t *n_sat)
{
    const int32_t r = (int32_t)(((int64_t)acc * mult + round) >> 32) >> sh;
    /* __builtin_arm_ssat: ACLE's __ssat macro trips -Wsign-conversion in GCC 12's header */
    int32_t y = (int32_t)__builtin_arm_ssat(r, 16);
    *n_sat += (y != r) ? 1u : 0u;
    y = (y < floor) ? floor : y;
    return (int16_t)y;
}

/* Four inputs of two rows, x loaded once for both: 3 LDRD + 4 SMLAD. Always inlined, so the
 * pointers and accumulators stay in registers. */
static inline __attribute__((always_inline)) void smlad_rows4(const int16_t **xp,
                                                              const int16_t **w0,
                                                              const int16_t **w1, int32_t *acc0,
                                                              int32_t *acc1)
{
    int32_t xa, xb, wa, wb, va, vb;
    next_quad(xp, &xa, &xb);
    next_quad(w0, &wa, &wb);
    next_quad(w1, &va, &vb);
    *acc0 = __smlad(wa, xa, *acc0);
    *acc1 = __smlad(va, xa, *acc1);
    *acc0 = __smlad(wb, xb, *acc0);
    *acc1 = __smlad(vb, xb, *acc1);
}

/* floor(a * b / 2^32): SMMUL, the high word alone (SMLAL needs the 64-bit rounding term in two
 * registers and a copy of it per row). */
static inline int32_t smmul(int32_t a, int32_t b)
{
    int32_t r;
    __asm__("smmul %0, %1, %2" : "=r"(r) : "r"(a), "r"(b));
    return r;
}

/* requantize() for shift >= 33: the rounding term 2^(shift-1) has a zero low word, so
 * floor((acc * mult + 2^(shift-1)) / 2^32) = smmul(acc, mult) + 2^(shift-33) exactly, then the
 * ASR by shift - 32 (|smmul| < 2^30, so the add cannot overflow). The ReLU is a constant of
 * the caller: with it the floor is 0 (one BIC), without it SSAT's floor is already -32768. */
static inline int16_t requantize_mul_hi(int32_t acc, int32_t mult, int32_t round_hi, uint32_t sh,
                                        bool relu, uint32_t *n_sat)
{
    const int32_t r = (smmul(acc, mult) + round_hi) >> sh;
    int32_t y = (int32_t)__builtin_arm_ssat(r, 16);
    *n_sat += (y != r) ? 1u : 0u;
    if (relu) {
        y = (y < 0) ? 0 : y;
    }
    return (int16_t)y;
}

/* The kernel below for the layers every exported network has: shift >= 33 and n_in a multiple
 * of 8 (no pair tail), one copy per ReLU setting. Same bits as requantize(). */
static inline __attribute__((always_inline)) uint32_t
dense_dsp_x8(const ss_dense_t *layer, const int16_t *x, int16_t *y, bool relu)
{
    const uint16_t n_in = layer->n_in;
    const uint16_t n_out = layer->n_out;
    const int32_t mult = layer->mult;
    const uint32_t sh = layer->shift - 32u;
    const int32_t round_hi = (int32_t)1 << (sh - 1u);
    const int16_t *const x_end = x + n_in;
    const int16_t *w0 = layer->weights;
    const int32_t *bias = layer->bias;
    int16_t *const y_end2 = y + (n_out & ~1u);
    uint32_t n_sat = 0;

    for (; y < y_end2; y += 2, bias += 2) {
        const int16_t *w1 = w0 + n_in;
        const int16_t *xp = x;
        int32_t acc0 = bias[0];
        int32_t acc1 = bias[1];
        do {
            smlad_rows4(&xp, &w0, &w1, &acc0, &acc1);
            smlad_rows4(&xp, &w0, &w1, &acc0, &acc1);
        } while (xp < x_end);
        y[0] = requantize_mul_hi(acc0, mult, round_hi, sh, relu, &n_sat);
        y[1] = requantize_mul_hi(acc1, mult, round_hi, sh, relu, &n_sat);
        w0 = w1;
    }
    if ((n_out & 1u) != 0u) { /* odd last row */
        int32_t acc = bias[0];
        for (const int16_t *xp = x; xp < x_end;) {
            int32_t xa, xb, wa, wb;
            next_quad(&xp, &xa, &xb);
            next_quad(&w0, &wa, &wb);
            acc = __smlad(wb, xb, __smlad(wa, xa, acc));
        }
        y[0] = requantize_mul_hi(acc, mult, round_hi, sh, relu, &n_sat);
    }
    return n_sat;
}

/* SMLAD kernel: two rows per pass share each x load, eight inputs per loop turn, word-aligned
 * weights and x read with LDRD (four int16 per load): 6 LDRD + 8 SMLAD + compare + branch per 16
 * MACs. Layers it does not cover (shift < 32, weights not word aligned) run the portable kernel:
 * the same bits, more instructions. */
static uint32_t dense_dsp(const ss_dense_t *layer, const int16_t *x, int16_t *y)
{
    if (layer->shift < 32u || (((uintptr_t)layer->weights | (uintptr_t)x) & 3u) != 0u) {
        return dense_portable(layer, x, y);
    }
    if (layer->shift >= 33u && (layer->n_in & 7u) == 0u && layer->n_in != 0u) {
        return layer->relu ? dense_dsp_x8(layer, x, y, true) : dense_dsp_x8(layer, x, y, false);
    }
    const uint16_t n_in = layer->n_in;
    const uint16_t n_out = layer->n_out;
    const int32_t mult = layer->mult;
    const uint32_t sh = layer->shift - 32u;
    const int64_t round = round_term(layer->shift);
    const int32_t floor = layer->relu ? 0 : INT16_MIN;
    const int16_t *const x_end = x + n_in;
    const int16_t *const x_end8 = x + (n_in & ~7u);
    const int16_t *w0 = layer->weights;
    const int32_t *bias = layer->bias;
    int16_t *const y_end2 = y + (n_out & ~1u);
    uint32_t n_sat = 0;

    for (; y < y_end2; y += 2, bias += 2) {
        /* rows are n_in (even) int16 apart, so every row is word aligned like the first */
        const int16_t *w1 = w0 + n_in;
        const int16_t *xp = x;
        int32_t acc0 = bias[0];
        int32_t acc1 = bias[1];
        while (xp < x_end8) {
            smlad_rows4(&xp, &w0, &w1, &acc0, &acc1);
            smlad_rows4(&xp, &w0, &w1, &acc0, &acc1);
        }
        while (xp < x_end) {
            const int32_t xv = next_pair(&xp);
            acc0 = __smlad(next_pair(&w0), xv, acc0);
            acc1 = __smlad(next_pair(&w1), xv, acc1);
        }
        y[0] = requantize_hi(acc0, mult, round, sh, floor, &n_sat);
        y[1] = requantize_hi(acc1, mult, round, sh, floor, &n_sat);
        w0 = w1; /* w1 ended at the start of the next row pair */
    }
    if ((n_out & 1u) != 0u) { /* odd last row */
        int32_t acc = bias[0];
        for (const int16_t *xp = x; xp < x_end;) {
            acc = __smlad(next_pair(&w0), next_pair(&xp), acc);
        }
        y[0] = requantize_hi(acc, mult, round, sh, floor, &n_sat);
    }
    return n_sat;
}
#endif

uint32_t ss_dense_q15(const ss_dense_t *layer, const int16_t *x, int16_t *y)
{
#if SS_MLP_USE_DSP
    return dense_dsp(layer, x, y);
#else
    return dense_portable(layer, x, y);
#endif
}

/* Activations between layers; word aligned for the pair loads. One context only. */
static _Alignas(4) int16_t s_act[2][SS_MLP_MAX_WIDTH];

/* One network: raw inputs -> its last layer's outputs (4, or 1 for a check), status bits. */
static void infer_network(const ss_model_t *model, const int32_t raw_in[], int32_t out_raw[],
                          uint8_t *status)
{
    uint8_t st = 0;
    uint32_t n_sat = 0;
    int16_t *cur = s_act[0];
    int16_t *nxt = s_act[1];

    const uint16_t n0 = model->layers[0].n_in;
    for (uint16_t k = 0; k < n0; k++) {
        if (k >= model->n_inputs) {
            cur[k] = 0; /* padding inputs */
            continue;
        }
        const int32_t r = raw_in[k];
        if (r < model->in_min[k] || r > model->in_max[k]) {
            st |= SS_MLP_STATUS_OUT_OF_REGION;
        }
        const int64_t v = ((int64_t)r - model->in_offset[k]) * (int64_t)model->in_mult[k];
        cur[k] = sat16(rshift_round_wide(v, model->in_shift[k]), &n_sat);
    }

    for (uint8_t l = 0; l < model->n_layers; l++) {
        n_sat += ss_dense_q15(&model->layers[l], cur, nxt);
        int16_t *t = cur;
        cur = nxt;
        nxt = t;
    }

    const uint16_t n_out = model->layers[model->n_layers - 1u].n_out;
    for (unsigned k = 0; k < n_out; k++) {
        const int64_t lo = (k % 2u == 0u) ? SS_MLP_XDOT_RAW_MIN : SS_MLP_Y_RAW_MIN;
        const int64_t hi = (k % 2u == 0u) ? SS_MLP_XDOT_RAW_MAX : SS_MLP_Y_RAW_MAX;
        int64_t v = rshift_round((int64_t)cur[k] * model->out_mult[k], model->out_shift[k]) +
                    model->out_offset[k];
        if (v < lo || v > hi) {
            v = (v < lo) ? lo : hi;
            n_sat++;
        }
        out_raw[k] = (int32_t)v;
    }
    if (n_sat != 0u) {
        st |= SS_MLP_STATUS_SATURATED;
    }
    if (model->state_check != 0u) { /* ss_model_check: only on a 4-output network */
        for (unsigned k = 0; k < 2u; k++) {
            if (out_raw[k] < model->state_min[k] || out_raw[k] > model->state_max[k]) {
                st |= SS_MLP_STATUS_OUT_OF_REGION;
            }
        }
    }
    *status = st;
}

int ss_mlp_infer_network(const ss_model_t *model, const int32_t raw_in[], int32_t out_raw[],
                         uint8_t *status)
{
    if (model == NULL || raw_in == NULL || out_raw == NULL || status == NULL) {
        return -1;
    }
    infer_network(model, raw_in, out_raw, status);
    return 0;
}

int ss_mlp_infer(const ss_model_t *model, const int32_t raw_in[], int32_t out_raw[4],
                 uint8_t *status)
{
    if (model == NULL || raw_in == NULL || out_raw == NULL || status == NULL) {
        return -1;
    }
    infer_network(model, raw_in, out_raw, status);
    if (model->check != NULL) {
        int32_t residual = 0;
        uint8_t check_status = 0;
        infer_network(model->check, raw_in, &residual, &check_status);
        if (residual > model->check_limit_us || residual < -model->check_limit_us) {
            *status |= SS_MLP_STATUS_INCONSISTENT;
        }
    }
    return 0;
}

static bool shift_ok(uint8_t s)
{
    return s >= 1u && s <= 62u;
}

static ss_model_status_t check_layer(const ss_dense_t *layer)
{
    if (layer->weights == NULL || layer->bias == NULL) {
        return SS_MODEL_ERR_NULL;
    }
    if (layer->n_in == 0u || layer->n_out == 0u || layer->n_in > SS_MLP_MAX_WIDTH ||
        layer->n_out > SS_MLP_MAX_WIDTH) {
        return SS_MODEL_ERR_WIDTH;
    }
    if (layer->n_in % 2u != 0u) {
        return SS_MODEL_ERR_ODD_N_IN;
    }
    if (layer->mult <= 0 || !shift_ok(layer->shift) || layer->relu > 1u) {
        return SS_MODEL_ERR_REQUANT;
    }
    for (uint16_t o = 0; o < layer->n_out; o++) {
        const int16_t *w = layer->weights + (size_t)o * layer->n_in;
        int64_t sum_abs = 0;
        for (uint16_t i = 0; i < layer->n_in; i++) {
            sum_abs += (w[i] < 0) ? -(int64_t)w[i] : (int64_t)w[i];
        }
        const int64_t b = layer->bias[o];
        const int64_t bound = ((b < 0) ? -b : b) + 32768 * sum_abs;
        if (bound > INT32_MAX) {
            return SS_MODEL_ERR_OVERFLOW;
        }
    }
    return SS_MODEL_OK;
}

static ss_model_status_t check_network(const ss_model_t *model, uint16_t n_outputs);

/* The corner is off ({0, 0}) or inside the outputs' raw range on both axes. */
static bool selfcal_corner_ok(const int32_t corner[2])
{
    if (corner[0] == 0 && corner[1] == 0) {
        return true;
    }
    return corner[0] >= 1 && corner[0] <= SS_MLP_XDOT_RAW_MAX && corner[1] >= 1 &&
           corner[1] <= SS_MLP_Y_RAW_MAX;
}

/* A model that self-calibrates needs its bias network; the networks under a model (check,
 * selfcal_net) have none of their own. Window 0 leaves clip, noise, deadband and corner unused,
 * whatever they hold. */
static bool selfcal_ok(const ss_model_t *model)
{
    if (model->selfcal_window == 0u) {
        return true;
    }
    return model->selfcal_net != NULL && model->selfcal_window <= SS_MODEL_SELFCAL_MAX_WINDOW &&
           selfcal_corner_ok(model->selfcal_corner_raw) && model->selfcal_clip_us >= 1 &&
           model->selfcal_clip_us <= SS_MODEL_SELFCAL_MAX_US && model->selfcal_noise_us >= 0 &&
           model->selfcal_noise_us <= SS_MODEL_SELFCAL_MAX_US && model->selfcal_deadband_us >= 0 &&
           model->selfcal_deadband_us <= SS_MODEL_SELFCAL_MAX_US;
}

/* The two-window limit and its learning (ss_innovation.h): an estimator's fields only. Without a
 * floor the gain and rate are unused and must be 0, so a model cannot seem to learn and not;
 * with one, the bounds keep every step of ss_innovation_step inside int32 and its shifts
 * defined. */
static bool innovation_ok(const ss_model_t *model, uint16_t n_outputs)
{
    const int32_t limit = model->innovation_limit_raw;
    const int32_t floor_raw = model->innovation_floor_raw;
    if (limit < 0 || floor_raw < 0) {
        return false;
    }
    if (n_outputs != SS_MLP_N_OUTPUTS &&
        (limit != 0 || floor_raw != 0 || model->innovation_gain_q8 != 0u ||
         model->innovation_rate_shift != 0u)) {
        return false;
    }
    if (floor_raw == 0) {
        return model->innovation_gain_q8 == 0u && model->innovation_rate_shift == 0u;
    }
    return floor_raw <= limit && limit <= SS_MODEL_INNOVATION_LEARN_MAX_RAW &&
           model->innovation_gain_q8 >= 256u && model->innovation_gain_q8 <= 4096u &&
           model->innovation_rate_shift >= 1u && model->innovation_rate_shift <= 8u;
}

/* A network under a model: n_inputs raw inputs, one output, nothing under it. */
static bool sub_network_shape_ok(const ss_model_t *net, uint8_t n_inputs)
{
    return net->n_inputs == n_inputs && net->check == NULL && net->selfcal_net == NULL &&
           net->selfcal_window == 0u && net->noise_net == NULL && net->noise_scale_q16 == 0u;
}

/* The switch-noise network teaches a learned limit: it needs the floor, and its scale. */
static ss_model_status_t check_noise(const ss_model_t *model)
{
    const ss_model_t *n = model->noise_net;
    if (n == NULL) {
        return model->noise_scale_q16 == 0u ? SS_MODEL_OK : SS_MODEL_ERR_NOISE;
    }
    if (!sub_network_shape_ok(n, SS_MLP_PAIR_INPUTS) || model->innovation_floor_raw <= 0 ||
        model->noise_scale_q16 == 0u || model->noise_scale_q16 > (uint32_t)INT32_MAX) {
        return SS_MODEL_ERR_NOISE;
    }
    return check_network(n, 1u);
}

ss_model_status_t ss_model_check(const ss_model_t *model)
{
    if (model == NULL) {
        return SS_MODEL_ERR_NULL;
    }
    const ss_model_status_t st = check_network(model, SS_MLP_N_OUTPUTS);
    if (st != SS_MODEL_OK) {
        return st;
    }
    const ss_model_t *c = model->check;
    if (c != NULL) {
        if (!sub_network_shape_ok(c, SS_MLP_MAX_INPUTS) || model->check_limit_us < 0) {
            return SS_MODEL_ERR_CHECK;
        }
        const ss_model_status_t cst = check_network(c, 1u);
        if (cst != SS_MODEL_OK) {
            return cst;
        }
    }
    if (!selfcal_ok(model)) {
        return SS_MODEL_ERR_SELFCAL;
    }
    const ss_model_t *b = model->selfcal_net;
    if (b != NULL) {
        if (!sub_network_shape_ok(b, SS_MLP_MAX_INPUTS)) {
            return SS_MODEL_ERR_SELFCAL;
        }
        const ss_model_status_t bst = check_network(b, 1u);
        if (bst != SS_MODEL_OK) {
            return bst;
        }
    }
    return check_noise(model);
}

/* Everything but the check: sizes, scalings, the state range and the two-window limit (an
 * estimator's only), the chain, n_outputs outputs. */
static ss_model_status_t check_network(const ss_model_t *model, uint16_t n_outputs)
{
    if (model->layers == NULL) {
        return SS_MODEL_ERR_NULL;
    }
    if (model->n_layers == 0u || model->n_layers > SS_MLP_MAX_LAYERS) {
        return SS_MODEL_ERR_N_LAYERS;
    }
    /* 11 inputs only for a network under a model (one output): ss_model_check places it */
    if (model->n_inputs != 4u && model->n_inputs != 7u &&
        (model->n_inputs != SS_MLP_PAIR_INPUTS || n_outputs != 1u)) {
        return SS_MODEL_ERR_N_INPUTS;
    }
    for (unsigned k = 0; k < model->n_inputs; k++) {
        if (!shift_ok(model->in_shift[k]) || model->in_min[k] > model->in_max[k]) {
            return SS_MODEL_ERR_IN_SCALING;
        }
    }
    for (unsigned k = 0; k < n_outputs; k++) {
        if (!shift_ok(model->out_shift[k])) {
            return SS_MODEL_ERR_OUT_SCALING;
        }
    }
    if (model->state_check > 1u ||
        (model->state_check == 1u &&
         (n_outputs != SS_MLP_N_OUTPUTS || model->state_min[0] > model->state_max[0] ||
          model->state_min[1] > model->state_max[1]))) {
        return SS_MODEL_ERR_STATE_RANGE;
    }
    if (!innovation_ok(model, n_outputs)) {
        return SS_MODEL_ERR_INNOVATION;
    }
    for (uint8_t l = 0; l < model->n_layers; l++) {
        const ss_dense_t *layer = &model->layers[l];
        const ss_model_status_t st = check_layer(layer);
        if (st != SS_MODEL_OK) {
            return st;
        }
        if (l == 0u && layer->n_in < model->n_inputs) {
            return SS_MODEL_ERR_N_INPUTS;
        }
        if (l > 0u && layer->n_in != model->layers[l - 1u].n_out) {
            return SS_MODEL_ERR_CHAIN;
        }
    }
    const ss_dense_t *last = &model->layers[model->n_layers - 1u];
    if (last->n_out != n_outputs) {
        return SS_MODEL_ERR_N_OUTPUTS;
    }
    if (last->relu != 0u) {
        return SS_MODEL_ERR_LAST_RELU;
    }
    return SS_MODEL_OK;
}

const char *ss_model_status_str(ss_model_status_t status)
{
    switch (status) {
    case SS_MODEL_OK: return "ok";
    case SS_MODEL_ERR_NULL: return "NULL model, layer, weights or bias pointer";
    case SS_MODEL_ERR_N_INPUTS:
        return "n_inputs not 4 or 7 (11 for a noise net), or above the first layer's n_in";
    case SS_MODEL_ERR_N_LAYERS: return "n_layers 0 or above SS_MLP_MAX_LAYERS";
    case SS_MODEL_ERR_WIDTH: return "layer n_in/n_out 0 or above SS_MLP_MAX_WIDTH";
    case SS_MODEL_ERR_ODD_N_IN: return "layer n_in not even";
    case SS_MODEL_ERR_CHAIN: return "layer n_in differs from the previous layer's n_out";
    case SS_MODEL_ERR_N_OUTPUTS: return "last layer does not have 4 outputs (a check: 1)";
    case SS_MODEL_ERR_REQUANT: return "layer mult <= 0, shift outside 1..62 or relu not 0/1";
    case SS_MODEL_ERR_LAST_RELU: return "last layer has a ReLU";
    case SS_MODEL_ERR_OVERFLOW: return "a row can overflow the int32 accumulator";
    case SS_MODEL_ERR_IN_SCALING: return "input shift outside 1..62 or in_min > in_max";
    case SS_MODEL_ERR_OUT_SCALING: return "output shift outside 1..62";
    case SS_MODEL_ERR_CHECK: return "check model not 7 inputs, nested, or negative limit";
    case SS_MODEL_ERR_NOISE:
        return "switch-noise network not 11 inputs, nested, without a floor, or bad scale";
    case SS_MODEL_ERR_SELFCAL:
        return "selfcal_window without a selfcal_net or above 1024, clip or noise out of range, "
               "or a selfcal_net not 7 inputs or nested";
    case SS_MODEL_ERR_STATE_RANGE:
        return "state_check not 0/1, or set with state_min > state_max or without 4 outputs";
    case SS_MODEL_ERR_INNOVATION:
        return "innovation_limit_raw negative, or set on a network without 4 outputs; or "
               "innovation_floor_raw outside 0..innovation_limit_raw, set with a limit above "
               "2^19, with gain outside 256..4096 or rate shift outside 1..8, or 0 with a gain "
               "or rate shift";
    }
    return "unknown model status";
}

uint32_t ss_mlp_macs(const ss_model_t *model)
{
    uint32_t macs = 0;
    for (uint8_t l = 0; l < model->n_layers; l++) {
        macs += (uint32_t)model->layers[l].n_in * model->layers[l].n_out;
    }
    return (model->check != NULL) ? macs + ss_mlp_macs(model->check) : macs;
}
