/* The two-window check with a limit learned from the switch (ss_innovation.h). */
#include "ss_innovation.h"

#include <stdbool.h>
#include <stddef.h>

/* A model that learns: a floor, and (ss_model_check) a gain and rate shift in range. */
static bool learns(const ss_model_t *model)
{
    return model->innovation_floor_raw > 0;
}

void ss_innovation_init(ss_innovation_t *t, const ss_model_t *model)
{
    t->mean_q4 = 0;
    /* the gain test only keeps an unchecked model from dividing by 0 */
    if (model == NULL || model->innovation_limit_raw <= 0 || !learns(model) ||
        model->innovation_gain_q8 == 0u) {
        return;
    }
    /* rounded up, so the first limit is the card's exactly; limit <= 2^19 (ss_model_check):
     * (limit << 12) + gain fits 32 bits */
    const uint32_t gain = model->innovation_gain_q8;
    t->mean_q4 = (int32_t)((((uint32_t)model->innovation_limit_raw << 12) + gain - 1u) / gain);
}

int32_t ss_innovation_limit(const ss_innovation_t *t, const ss_model_t *model)
{
    if (model == NULL || model->innovation_limit_raw <= 0) {
        return 0;
    }
    if (!learns(model)) {
        return model->innovation_limit_raw;
    }
    /* mean_q4 >= 0 (it starts there and only moves toward values >= 0): a defined shift */
    const int64_t l = ((int64_t)t->mean_q4 * model->innovation_gain_q8) >> 12;
    if (l < model->innovation_floor_raw) {
        return model->innovation_floor_raw;
    }
    if (l > model->innovation_limit_raw) {
        return model->innovation_limit_raw;
    }
    return (int32_t)l;
}

static int64_t magnitude(int32_t y_prev_next_raw, int32_t y_raw)
{
    const int64_t d = (int64_t)y_raw - y_prev_next_raw; /* any int32 pair: no overflow */
    return (d < 0) ? -d : d;
}

uint8_t ss_innovation_flag(const ss_innovation_t *t, const ss_model_t *model,
                           int32_t y_prev_next_raw, int32_t y_raw)
{
    if (model == NULL || model->innovation_limit_raw <= 0) {
        return 0u;
    }
    const int64_t mag = magnitude(y_prev_next_raw, y_raw);
    return (mag > ss_innovation_limit(t, model)) ? SS_MLP_STATUS_INCONSISTENT : 0u;
}

int32_t ss_innovation_noise_taught(const ss_model_t *model, int32_t noise_us)
{
    if (model == NULL) {
        return 0;
    }
    const int64_t mag = (noise_us < 0) ? -(int64_t)noise_us : (int64_t)noise_us;
    /* |noise| <= 2^31, scale < 2^31: the product fits int64 */
    const int64_t v = (mag * (int64_t)model->noise_scale_q16) >> 16;
    return (v > INT32_MAX) ? INT32_MAX : (int32_t)v;
}

int32_t ss_innovation_pair_noise(const ss_model_t *model, const int32_t prev_raw[],
                                 const int32_t raw[])
{
    if (model == NULL || model->noise_net == NULL || prev_raw == NULL || raw == NULL) {
        return 0;
    }
    int32_t pair[SS_MLP_PAIR_INPUTS];
    for (unsigned k = 0; k < SS_MLP_MAX_INPUTS; k++) {
        pair[k] = raw[k];
    }
    pair[SS_MLP_MAX_INPUTS + 0u] = prev_raw[0]; /* t_flight of window i-1 */
    pair[SS_MLP_MAX_INPUTS + 1u] = prev_raw[4]; /* its t_stance_prev, phi_td_prev, */
    pair[SS_MLP_MAX_INPUTS + 2u] = prev_raw[5]; /* leg_length_td_prev: stance i-2 */
    pair[SS_MLP_MAX_INPUTS + 3u] = prev_raw[6];
    int32_t residual = 0;
    uint8_t status = 0u;
    (void)ss_mlp_infer_network(model->noise_net, pair, &residual, &status);
    return residual;
}

void ss_innovation_learn(ss_innovation_t *t, const ss_model_t *model, int32_t y_prev_next_raw,
                         int32_t y_raw, bool learn, int32_t noise_us)
{
    if (model == NULL || model->innovation_limit_raw <= 0 || !learn || !learns(model)) {
        return;
    }
    const int32_t lim = ss_innovation_limit(t, model);
    const int64_t taught = (model->noise_net != NULL)
                               ? (int64_t)ss_innovation_noise_taught(model, noise_us)
                               : magnitude(y_prev_next_raw, y_raw);
    /* clipped at the limit: a terrain step is not a switch getting worse */
    const int64_t u = (taught < lim) ? taught : lim;
    const int32_t delta = (int32_t)(u << 4) - t->mean_q4; /* |.| <= 2^23 */
    const uint8_t s = model->innovation_rate_shift;
    /* toward zero either way, and no right shift of a negative value */
    const int32_t step = (delta >= 0) ? (delta >> s) : -((-delta) >> s);
    t->mean_q4 += step;
}

uint8_t ss_innovation_step(ss_innovation_t *t, const ss_model_t *model, int32_t y_prev_next_raw,
                           int32_t y_raw, bool learn, int32_t noise_us)
{
    /* decided on the limit before this stride moves it */
    const uint8_t result = ss_innovation_flag(t, model, y_prev_next_raw, y_raw);
    ss_innovation_learn(t, model, y_prev_next_raw, y_raw, learn, noise_us);
    return result;
}
