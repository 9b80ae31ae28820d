/* Timing-bias self-calibration: a running average of the per-stride bias measurements, applied
 * beyond its own uncertainty (ss_selfcal.h). */
#include "ss_selfcal.h"

#include <stddef.h>
#include <string.h>

#define Q8_ONE      256
#define MAX_BIAS_Q8 (SS_SELFCAL_MAX_BIAS_US * Q8_ONE)

static int32_t clamp_bias_us(int32_t us)
{
    return us > SS_SELFCAL_MAX_BIAS_US    ? SS_SELFCAL_MAX_BIAS_US
           : us < -SS_SELFCAL_MAX_BIAS_US ? -SS_SELFCAL_MAX_BIAS_US
                                          : us;
}

static int32_t clamp_bias_q8(int32_t q8)
{
    return q8 > MAX_BIAS_Q8 ? MAX_BIAS_Q8 : q8 < -MAX_BIAS_Q8 ? -MAX_BIAS_Q8 : q8;
}

static int32_t clamp_i32(int32_t v, int32_t lo, int32_t hi)
{
    return v < lo ? lo : v > hi ? hi : v;
}

static int32_t sat32(int64_t v)
{
    return (int32_t)(v > INT32_MAX ? INT32_MAX : v < INT32_MIN ? INT32_MIN : v);
}

/* floor(sqrt(v)), bit by bit: no floating point on the node. */
static uint32_t isqrt_floor(uint32_t v)
{
    uint32_t root = 0;
    uint32_t bit = 1u << 30;
    while (bit > v) {
        bit >>= 2;
    }
    while (bit != 0u) {
        if (v >= root + bit) {
            v -= root + bit;
            root = (root >> 1) + bit;
        } else {
            root >>= 1;
        }
        bit >>= 2;
    }
    return root;
}

void ss_selfcal_init(ss_selfcal_t *c, const ss_model_t *model, int32_t initial_us, bool frozen)
{
    memset(c, 0, sizeof *c);
    c->initial_q8 = clamp_bias_us(initial_us) * Q8_ONE;
    c->bias_q8 = c->initial_q8;
    c->prior_q8 = c->initial_q8;
    const bool can_learn =
        model != NULL && model->selfcal_net != NULL && model->selfcal_window > 0u;
    if (!can_learn) {
        c->state = SS_SELFCAL_UNAVAILABLE;
        return;
    }
    c->window = model->selfcal_window;
    /* ss_model_check's ranges, kept here too: then e * 256 and every step fit in 32 bits */
    c->clip_us = clamp_i32(model->selfcal_clip_us, 0, SS_MODEL_SELFCAL_MAX_US);
    c->noise_us = clamp_i32(model->selfcal_noise_us, 0, SS_MODEL_SELFCAL_MAX_US);
    c->deadband_us = clamp_i32(model->selfcal_deadband_us, 0, SS_MODEL_SELFCAL_MAX_US);
    c->state = frozen ? SS_SELFCAL_FROZEN : SS_SELFCAL_LEARNING;
}

/* floor(var * 65536 / mag) for mag > 0 by long division in base 256, in 32 bits: mag <= 2^24
 * keeps every remainder * 256 below 2^32 (no 64-bit division, no library call on the M4). */
static uint32_t div_q16(uint32_t var, uint32_t mag)
{
    uint32_t q = var / mag;
    uint32_t r = var % mag;
    for (unsigned k = 0; k < 2u; k++) {
        r *= 256u;
        q = q * 256u + r / mag;
        r %= mag;
    }
    return q;
}

int32_t ss_selfcal_applied_q8(const ss_selfcal_t *c)
{
    if (c->n == 0u) {
        return c->prior_q8;
    }
    /* both within +-MAX_BIAS_Q8: |d| <= 2^24 */
    const int32_t d = c->bias_q8 - c->prior_q8;
    const uint32_t mag = d < 0 ? (uint32_t)-d : (uint32_t)d;
    const uint32_t var = (uint32_t)(c->noise_us * c->noise_us) / c->n; /* us^2, <= 2^30 */
    /* the network's own error at a steady gait is no bias: a deviation inside it stays unapplied
     * (deadband^2 <= 2^30, so the sum fits 32 bits) */
    const uint32_t dead = (uint32_t)(c->deadband_us * c->deadband_us);
    if ((uint64_t)mag * mag <= (uint64_t)(var + dead) << 16) {
        return c->prior_q8;
    }
    /* here var * 65536 < mag^2, so the quotient is below mag and the result lies between the
     * prior and the average */
    const int32_t shrink = (int32_t)div_q16(var, mag);
    return c->prior_q8 + d - (d < 0 ? -shrink : shrink);
}

int32_t ss_selfcal_bias_us(const ss_selfcal_t *c)
{
    return (ss_selfcal_applied_q8(c) + Q8_ONE / 2) >> 8;
}

uint16_t ss_selfcal_std_us(const ss_selfcal_t *c)
{
    if (c->n == 0u) {
        return SS_SELFCAL_STD_UNKNOWN;
    }
    const uint32_t noise = (uint32_t)c->noise_us;
    const uint32_t root = isqrt_floor(noise * noise / c->n);
    return (uint16_t)(root > SS_SELFCAL_STD_MAX ? SS_SELFCAL_STD_MAX : root);
}

void ss_selfcal_correct(const ss_selfcal_t *c, uint8_t n_inputs, const int32_t raw[], int32_t out[])
{
    const unsigned n = n_inputs > SS_MLP_MAX_INPUTS ? SS_MLP_MAX_INPUTS : n_inputs;
    const int64_t b = ss_selfcal_bias_us(c);
    for (unsigned k = 0; k < n; k++) {
        out[k] = raw[k];
    }
    /* a late touchdown and an early liftoff lengthen the flight and shorten each stance */
    if (n > 0u) {
        out[0] = sat32((int64_t)raw[0] - b);
    }
    if (n > 1u) {
        out[1] = sat32((int64_t)raw[1] + b);
    }
    if (n > 4u) {
        out[4] = sat32((int64_t)raw[4] + b);
    }
}

bool ss_selfcal_update(ss_selfcal_t *c, int32_t e_us, bool usable)
{
    if (c->state != SS_SELFCAL_LEARNING) {
        return false;
    }
    if (!usable || e_us > c->clip_us || e_us < -c->clip_us) {
        c->skipped++;
        return false;
    }
    /* the stride's measurement b + e against the average; |b * 256 - bias_q8| <= |d| + 128 and
     * |e| <= 32767 keep dev within 2e7, noise <= 32767 the gate within 3.4e7 */
    const int32_t dev = (ss_selfcal_bias_us(c) + e_us) * Q8_ONE - c->bias_q8;
    const int32_t gate = SS_SELFCAL_GATE_SIGMAS * c->noise_us * Q8_ONE;
    if (c->n > 0u && c->noise_us > 0 && (dev > gate || dev < -gate)) {
        c->outliers++;
        if (c->outliers < SS_SELFCAL_REACQUIRE) {
            c->skipped++;
            return false;
        }
        c->n = 0; /* they keep coming: the bias moved, start the average again */
    }
    c->outliers = 0;
    if (c->n < c->window) {
        c->n++;
    }
    /* dev / n in 1/256 us, rounded half away from zero, so the Python reference can match it
     * (one SDIV on the M4) */
    const int32_t n = c->n;
    const int32_t step = dev >= 0 ? (dev + n / 2) / n : -((-dev + n / 2) / n);
    c->bias_q8 = clamp_bias_q8(c->bias_q8 + step);
    c->updates++;
    return true;
}

void ss_selfcal_learn(ss_selfcal_t *c)
{
    if (c->state != SS_SELFCAL_UNAVAILABLE) {
        c->state = SS_SELFCAL_LEARNING;
    }
}

void ss_selfcal_freeze(ss_selfcal_t *c)
{
    if (c->state != SS_SELFCAL_UNAVAILABLE) {
        c->state = SS_SELFCAL_FROZEN;
    }
}

void ss_selfcal_reset(ss_selfcal_t *c)
{
    c->bias_q8 = c->initial_q8;
    c->prior_q8 = c->initial_q8;
    c->n = 0;
    c->outliers = 0;
    ss_selfcal_learn(c);
}

void ss_selfcal_set(ss_selfcal_t *c, int32_t us)
{
    c->bias_q8 = clamp_bias_us(us) * Q8_ONE;
    c->prior_q8 = c->bias_q8;
    c->n = 0;
    c->outliers = 0;
    ss_selfcal_freeze(c);
}

int ss_selfcal_estimate(const ss_selfcal_t *c, const ss_model_t *model, const int32_t raw[],
                        int32_t out_raw[4], uint8_t *status)
{
    if (c == NULL || model == NULL || raw == NULL || out_raw == NULL || status == NULL) {
        return -1;
    }
    const ss_model_t *check = model->check;
    const uint8_t n_in = check != NULL ? check->n_inputs : model->n_inputs;
    int32_t corr[SS_MLP_MAX_INPUTS];
    ss_selfcal_correct(c, n_in, raw, corr);
    bool inconsistent = false;
    if (check != NULL) {
        int32_t e = 0;
        uint8_t check_status = 0;
        (void)ss_mlp_infer_network(check, corr, &e, &check_status);
        inconsistent = e > model->check_limit_us || e < -model->check_limit_us;
    }
    uint8_t st = 0;
    (void)ss_mlp_infer_network(model, corr, out_raw, &st);
    *status = (uint8_t)(st | (inconsistent ? SS_MLP_STATUS_INCONSISTENT : 0u));
    return 0;
}

bool ss_selfcal_learnable(const ss_model_t *model, const int32_t est_raw[])
{
    if (model == NULL || est_raw == NULL) {
        return false;
    }
    const int32_t *corner = model->selfcal_corner_raw;
    if (corner[0] == 0 && corner[1] == 0) {
        return true;
    }
    return est_raw[0] >= corner[0] || est_raw[1] >= corner[1];
}

bool ss_selfcal_observe(ss_selfcal_t *c, const ss_model_t *model, const int32_t raw[],
                        const int32_t est_raw[], bool usable)
{
    if (c == NULL || model == NULL || raw == NULL || est_raw == NULL ||
        model->selfcal_net == NULL || c->state != SS_SELFCAL_LEARNING) {
        return false;
    }
    const ss_model_t *net = model->selfcal_net;
    int32_t corr[SS_MLP_MAX_INPUTS];
    ss_selfcal_correct(c, net->n_inputs, raw, corr);
    int32_t e = 0;
    uint8_t net_status = 0;
    (void)ss_mlp_infer_network(net, corr, &e, &net_status);
    const bool in_region = (net_status & SS_MLP_STATUS_OUT_OF_REGION) == 0u;
    return ss_selfcal_update(c, e, usable && in_region && ss_selfcal_learnable(model, est_raw));
}
