/* Harness (5): the timing-bias self-calibration (ss_selfcal) under hostile durations,
 * innovations and commands, against a shadow filter written here from docs/firmware.md.
 *
 * Input: a config byte (bits 0..1 the model: 0 the linked ss_model_default as it is, 1 the same
 * with window, clip, noise and deadband from the input (and its check as the bias network if it has none), 2 ss_model_four_input (no check), 3 the linked
 * model with self-calibration off; bit 2 start frozen), the start bias (int32, any value: init
 * clamps it), window, clip, noise and deadband (4 x uint16, mapped into their checked ranges), then ops
 * until the input ends:
 *   op & 3 == 0: one stride through ss_selfcal_estimate then ss_selfcal_observe, usable = op
 *                bit 2; bit 3 repeats the
 *                previous stride with t_flight and t_stance moved by an int16 (a drifting
 *                bias), else 7 int32 raw inputs;
 *   op & 3 == 1: ss_selfcal_update with an int32 innovation, usable = op bit 2;
 *   op & 3 == 2: a command, (op >> 2) % 5: query, learn, freeze, reset, set (an int32 value);
 *   op & 3 == 3: ss_selfcal_correct with an n_inputs byte and 7 int32 raw inputs.
 * After every op: the correction within +-SS_SELFCAL_MAX_BIAS_US (bias_q8 within 256 times that),
 * n <= window, the state one of the three and unavailable exactly when the model cannot
 * self-calibrate, BiasStd unknown exactly when n is 0; and bias_q8, prior, n, state and the counts
 * equal the shadow's. Each stride's outputs and status equal the networks run on the inputs the shadow
 * corrected (the networks themselves are fuzz_mlp's subject), outputs inside the DBC ranges. */
#include <string.h>

#include "fuzz_util.h"
#include "model_default.h"
#include "model_four_input.h"
#include "ss_selfcal.h"

#define MAX_Q8 ((int64_t)SS_SELFCAL_MAX_BIAS_US * 256)

typedef struct {
    int64_t bias_q8, prior_q8, initial_q8;
    uint32_t n, window;
    int64_t clip, noise, deadband;
    uint8_t state;
    uint32_t outliers;
    uint32_t updates, skipped;
} shadow_t;

static int64_t clamp64(int64_t v, int64_t lo, int64_t hi)
{
    return v < lo ? lo : v > hi ? hi : v;
}

/* The correction applied, 1/256 us: the average's deviation d from the prior, less var / d
 * (towards zero), where it exceeds sqrt(var + deadband^2); var = noise^2 / n. */
static int64_t shadow_applied_q8(const shadow_t *s)
{
    if (s->n == 0u) {
        return s->prior_q8;
    }
    const int64_t d = s->bias_q8 - s->prior_q8;
    const int64_t var = s->noise * s->noise / (int64_t)s->n * 65536;
    if (d * d <= var + s->deadband * s->deadband * 65536) {
        return s->prior_q8;
    }
    const int64_t mag = var / (d < 0 ? -d : d);
    return s->prior_q8 + d - (d < 0 ? -mag : mag);
}

/* The correction in us: round half up of the applied q8 / 256, by floor division. */
static int64_t shadow_us(const shadow_t *s)
{
    const int64_t q = shadow_applied_q8(s) + 128;
    return q >= 0 ? q / 256 : -((-q + 255) / 256);
}

static void shadow_correct(const shadow_t *s, unsigned n_in, const int32_t raw[7], int32_t out[7])
{
    const int64_t b = shadow_us(s);
    for (unsigned k = 0; k < n_in && k < 7u; k++) {
        int64_t v = raw[k];
        if (k == 0u) {
            v -= b;
        } else if (k == 1u || k == 4u) {
            v += b;
        }
        out[k] = (int32_t)clamp64(v, INT32_MIN, INT32_MAX);
    }
}

/* The stride measures shadow_us + e; dev, its distance from the average, / n rounded half away
 * from zero, from quotient and remainder. */
static bool shadow_update(shadow_t *s, int64_t e, bool usable)
{
    if (s->state != SS_SELFCAL_LEARNING) {
        return false;
    }
    if (!usable || e > s->clip || -e > s->clip) {
        s->skipped++;
        return false;
    }
    const int64_t dev = (shadow_us(s) + e) * 256 - s->bias_q8;
    if (s->n > 0u && s->noise > 0 && (dev > 4 * 256 * s->noise || -dev > 4 * 256 * s->noise)) {
        if (++s->outliers < 8u) {
            s->skipped++;
            return false;
        }
        s->n = 0;
    }
    s->outliers = 0;
    s->n = s->n < s->window ? s->n + 1u : s->n;
    const int64_t mag = dev < 0 ? -dev : dev;
    int64_t q = mag / (int64_t)s->n;
    if (2 * (mag % (int64_t)s->n) >= (int64_t)s->n) {
        q++;
    }
    s->bias_q8 = clamp64(s->bias_q8 + (dev < 0 ? -q : q), -MAX_Q8, MAX_Q8);
    s->updates++;
    return true;
}

static void shadow_command(shadow_t *s, unsigned action, int32_t value)
{
    const bool available = s->state != SS_SELFCAL_UNAVAILABLE;
    switch (action) {
    case 1: s->state = available ? SS_SELFCAL_LEARNING : s->state; break;
    case 2: s->state = available ? SS_SELFCAL_FROZEN : s->state; break;
    case 3:
        s->bias_q8 = s->initial_q8;
        s->prior_q8 = s->initial_q8;
        s->n = 0;
        s->outliers = 0;
        s->state = available ? SS_SELFCAL_LEARNING : s->state;
        break;
    case 4:
        s->bias_q8 = clamp64(value, -SS_SELFCAL_MAX_BIAS_US, SS_SELFCAL_MAX_BIAS_US) * 256;
        s->prior_q8 = s->bias_q8;
        s->n = 0;
        s->outliers = 0;
        s->state = available ? SS_SELFCAL_FROZEN : s->state;
        break;
    default: break;
    }
}

static void check_invariants(const ss_selfcal_t *c, const shadow_t *s, bool available)
{
    const int32_t us = ss_selfcal_bias_us(c);
    SS_FUZZ_CHECK(us >= -SS_SELFCAL_MAX_BIAS_US && us <= SS_SELFCAL_MAX_BIAS_US, "bias %d us",
                  (int)us);
    SS_FUZZ_CHECK(c->bias_q8 >= -MAX_Q8 && c->bias_q8 <= MAX_Q8, "bias_q8 %d", (int)c->bias_q8);
    SS_FUZZ_CHECK(c->n <= c->window, "n %u above the window %u", c->n, c->window);
    SS_FUZZ_CHECK(c->state <= SS_SELFCAL_FROZEN, "state %u", c->state);
    SS_FUZZ_CHECK((c->state == SS_SELFCAL_UNAVAILABLE) == !available, "state %u, available %d",
                  c->state, (int)available);
    SS_FUZZ_CHECK((ss_selfcal_std_us(c) == SS_SELFCAL_STD_UNKNOWN) == (c->n == 0u),
                  "std %u with n %u", ss_selfcal_std_us(c), c->n);
    SS_FUZZ_CHECK(c->prior_q8 == s->prior_q8, "prior %d/256, shadow %lld", (int)c->prior_q8,
                  (long long)s->prior_q8);
    SS_FUZZ_CHECK(c->bias_q8 == s->bias_q8 && c->n == s->n && c->state == s->state,
                  "filter %d/256 n %u state %u, shadow %lld n %u state %u", (int)c->bias_q8, c->n,
                  c->state, (long long)s->bias_q8, s->n, s->state);
    SS_FUZZ_CHECK(us == shadow_us(s), "bias %d us, shadow %lld", (int)us, (long long)shadow_us(s));
    SS_FUZZ_CHECK(c->outliers == s->outliers, "outliers %u, shadow %u", c->outliers,
                  (unsigned)s->outliers);
    SS_FUZZ_CHECK(c->updates == s->updates && c->skipped == s->skipped,
                  "updates %u skipped %u, shadow %u %u", (unsigned)c->updates, (unsigned)c->skipped,
                  (unsigned)s->updates, (unsigned)s->skipped);
}

static int32_t take_i32(ss_fuzz_in_t *in)
{
    const uint32_t u = ss_fuzz_take(in, 4);
    int32_t v;
    memcpy(&v, &u, sizeof v);
    return v;
}

static void stride(ss_selfcal_t *c, shadow_t *s, const ss_model_t *m, const int32_t raw[7],
                   bool usable)
{
    const ss_model_t *check = m->check;
    const unsigned n_in = check != NULL ? 7u : m->n_inputs;
    int32_t corr[7] = {0};
    uint8_t want_st = 0;
    shadow_correct(s, n_in, raw, corr);
    if (check != NULL) {
        int32_t e = 0;
        uint8_t cst = 0;
        SS_FUZZ_CHECK(ss_mlp_infer_network(check, corr, &e, &cst) == 0, "check refused");
        if (e > m->check_limit_us || e < -m->check_limit_us) {
            want_st |= SS_MLP_STATUS_INCONSISTENT;
        }
    }
    int32_t want[4];
    uint8_t net_st = 0;
    SS_FUZZ_CHECK(ss_mlp_infer_network(m, corr, want, &net_st) == 0, "network refused");
    want_st |= net_st;

    int32_t out[4];
    uint8_t st = 0xFFu;
    SS_FUZZ_CHECK(ss_selfcal_estimate(c, m, raw, out, &st) == 0, "estimate refused");
    SS_FUZZ_CHECK(st == want_st, "status 0x%x, want 0x%x", st, want_st);
    SS_FUZZ_CHECK((st & ~(SS_MLP_STATUS_OUT_OF_REGION | SS_MLP_STATUS_SATURATED |
                          SS_MLP_STATUS_INCONSISTENT)) == 0u,
                  "status 0x%x", st);
    for (unsigned k = 0; k < 4u; k++) {
        const int32_t lo = (k % 2u == 0u) ? SS_MLP_XDOT_RAW_MIN : SS_MLP_Y_RAW_MIN;
        const int32_t hi = (k % 2u == 0u) ? SS_MLP_XDOT_RAW_MAX : SS_MLP_Y_RAW_MAX;
        SS_FUZZ_CHECK(out[k] == want[k], "output %u = %d, want %d", k, (int)out[k], (int)want[k]);
        SS_FUZZ_CHECK(out[k] >= lo && out[k] <= hi, "output %u = %d", k, (int)out[k]);
    }

    /* then learning from it: the bias network on the same corrected inputs */
    const ss_model_t *net = m->selfcal_net;
    const bool learns = net != NULL && s->state == SS_SELFCAL_LEARNING;
    bool want_update = false;
    if (learns) {
        shadow_correct(s, 7u, raw, corr);
        int32_t e = 0;
        uint8_t nst = 0;
        SS_FUZZ_CHECK(ss_mlp_infer_network(net, corr, &e, &nst) == 0, "bias network refused");
        const int32_t *corner = m->selfcal_corner_raw;
        const bool outside =
            (corner[0] == 0 && corner[1] == 0) || out[0] >= corner[0] || out[1] >= corner[1];
        want_update =
            shadow_update(s, e, usable && outside && (nst & SS_MLP_STATUS_OUT_OF_REGION) == 0u);
    }
    SS_FUZZ_CHECK(ss_selfcal_observe(c, m, raw, out, usable) == want_update, "observe");
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static ss_model_t model; /* a copy whose self-calibration the input may set */
    ss_fuzz_in_t in = {data, size, 0};
    const uint32_t cfg = ss_fuzz_take(&in, 1);
    const int32_t initial = take_i32(&in);
    const uint32_t window = 1u + ss_fuzz_take(&in, 2) % SS_MODEL_SELFCAL_MAX_WINDOW;
    const uint32_t clip = 1u + ss_fuzz_take(&in, 2) % (uint32_t)SS_MODEL_SELFCAL_MAX_US;
    const uint32_t noise = ss_fuzz_take(&in, 2) % (uint32_t)(SS_MODEL_SELFCAL_MAX_US + 1);
    const uint32_t deadband = ss_fuzz_take(&in, 2) % (uint32_t)(SS_MODEL_SELFCAL_MAX_US + 1);
    switch (cfg & 3u) {
    case 0: model = ss_model_default; break;
    case 1:
        model = ss_model_default;
        if (model.selfcal_net == NULL) {
            model.selfcal_net = model.check; /* any 7-input, 1-output network will do */
        }
        model.selfcal_window = (uint16_t)window;
        model.selfcal_clip_us = (int32_t)clip;
        model.selfcal_noise_us = (int32_t)noise;
        model.selfcal_deadband_us = (int32_t)deadband;
        break;
    case 2: model = ss_model_four_input; break;
    default:
        model = ss_model_default;
        model.selfcal_window = 0;
        break;
    }
    SS_FUZZ_CHECK(ss_model_check(&model) == SS_MODEL_OK, "model refused");
    const bool available = model.selfcal_net != NULL && model.selfcal_window > 0u;
    const bool frozen = (cfg & 4u) != 0u;

    ss_selfcal_t c;
    ss_selfcal_init(&c, &model, initial, frozen);
    shadow_t s = {0};
    s.initial_q8 = clamp64(initial, -SS_SELFCAL_MAX_BIAS_US, SS_SELFCAL_MAX_BIAS_US) * 256;
    s.bias_q8 = s.initial_q8;
    s.prior_q8 = s.initial_q8;
    s.window = available ? model.selfcal_window : 0u;
    s.clip = available ? model.selfcal_clip_us : 0;
    s.noise = available ? model.selfcal_noise_us : 0;
    s.deadband = available ? model.selfcal_deadband_us : 0;
    s.state = !available ? SS_SELFCAL_UNAVAILABLE
              : frozen   ? SS_SELFCAL_FROZEN
                         : SS_SELFCAL_LEARNING;
    SS_FUZZ_CHECK(c.window == s.window, "window %u, model %u", c.window, s.window);
    check_invariants(&c, &s, available);

    int32_t raw[7] = {400000, 180000, 19000, 9000, 180000, 19000, 9000};
    while (ss_fuzz_more(&in)) {
        const uint32_t op = ss_fuzz_take(&in, 1);
        const bool usable = (op & 4u) != 0u;
        switch (op & 3u) {
        case 0:
            if (op & 8u) {
                const int32_t d = (int16_t)(uint16_t)ss_fuzz_take(&in, 2);
                raw[0] = (int32_t)clamp64((int64_t)raw[0] + d, INT32_MIN, INT32_MAX);
                raw[1] = (int32_t)clamp64((int64_t)raw[1] - d, INT32_MIN, INT32_MAX);
                raw[4] = raw[1];
            } else {
                for (unsigned k = 0; k < 7u; k++) {
                    raw[k] = take_i32(&in);
                }
            }
            stride(&c, &s, &model, raw, usable);
            break;
        case 1: {
            const int32_t e = take_i32(&in);
            const uint32_t before = s.updates;
            (void)shadow_update(&s, e, usable);
            SS_FUZZ_CHECK(ss_selfcal_update(&c, e, usable) == (s.updates != before),
                          "update result for e %d", (int)e);
            break;
        }
        case 2: {
            const unsigned action = (op >> 2) % 5u;
            const int32_t v = action == 4u ? take_i32(&in) : 0;
            shadow_command(&s, action, v);
            switch (action) {
            case 1: ss_selfcal_learn(&c); break;
            case 2: ss_selfcal_freeze(&c); break;
            case 3: ss_selfcal_reset(&c); break;
            case 4: ss_selfcal_set(&c, v); break;
            default: break;
            }
            break;
        }
        default: {
            const uint8_t n_in = (uint8_t)ss_fuzz_take(&in, 1);
            int32_t r[7], out[8], want[8];
            for (unsigned k = 0; k < 7u; k++) {
                r[k] = take_i32(&in);
            }
            memset(out, 0x5A, sizeof out);
            memset(want, 0x5A, sizeof want);
            ss_selfcal_correct(&c, n_in, r, out);
            shadow_correct(&s, n_in, r, want);
            SS_FUZZ_CHECK(memcmp(out, want, sizeof out) == 0, "correct(n_inputs %u)", n_in);
            break;
        }
        }
        check_invariants(&c, &s, available);
    }
    return 0;
}
