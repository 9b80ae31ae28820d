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

uint8_t ss_innovation_step(ss_innovation_t *t, const ss_model_t *model, int32_t y_prev_next_raw,
                           int32_t y_raw, bool learn)
{
    if (model == NULL || model->innovation_limit_raw <= 0) {
        return 0u;
    }
    const int64_t d = (int64_t)y_raw - y_prev_next_raw; /* any int32 pair: no overflow */
    const int64_t mag = (d < 0) ? -d : d;
    const int32_t lim = ss_innovation_limit(t, model);
    /* decided on the limit before this stride moves it */
    const uint8_t result = (mag > lim) ? SS_MLP_STATUS_INCONSISTENT : 0u;
    if (learn && learns(model)) {
        /* clipped at the limit: a terrain step is not a switch getting worse */
        const int64_t u = (mag < lim) ? mag : lim;
        const int32_t delta = (int32_t)(u << 4) - t->mean_q4; /* |.| <= 2^23 */
        const uint8_t s = model->innovation_rate_shift;
        /* toward zero either way, and no right shift of a negative value */
        const int32_t step = (delta >= 0) ? (delta >> s) : -((-delta) >> s);
        t->mean_q4 += step;
    }
    return result;
}
