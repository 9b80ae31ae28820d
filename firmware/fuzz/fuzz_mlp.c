/* Harness (3): the estimator's input conversion and the whole fixed-point network on the
 * committed models (ss_model_default, 7 inputs; ss_model_four_input) with arbitrary raw int32
 * inputs.
 *
 * Input: 1 byte picking the model, then 7 little-endian int32 raw inputs (missing bytes are 0).
 * Checks against docs/fixedpoint.md, evaluated here independently in 128-bit arithmetic (so no
 * intermediate can overflow, unlike the firmware's int64 with its add-free rounding):
 * every output equal to the oracle's, inside the DBC raw ranges (Xdot int16, Y uint16), Status
 * only 1, 32 and 128, OUT_OF_REGION exactly when a used input is outside [in_min, in_max] or
 * the apex estimate outside [state_min, state_max], SATURATED exactly when some sat16 or the
 * output clamp changed a value. (A state kept between calls in
 * the engine's static buffers would show as a mismatch in a later run.) */
#include <string.h>

#include "fuzz_util.h"
#include "model_default.h"
#include "model_four_input.h"

typedef __int128 i128;

/* rshift_round(v, s) = (v + 2^(s-1)) >> s with an arithmetic (floor) shift. */
__attribute__((no_sanitize("coverage"), noinline)) static i128 rshift_round(i128 v, unsigned s)
{
    return (v + ((i128)1 << (s - 1u))) >> s;
}

__attribute__((no_sanitize("coverage"), noinline)) static i128 sat16(i128 v, unsigned *n_sat)
{
    if (v < -32768 || v > 32767) {
        (*n_sat)++;
        return v < -32768 ? -32768 : 32767;
    }
    return v;
}

/* No coverage instrumentation in the oracle: its comparisons are not the code under test, and
 * tracing them cost two thirds of the run time. */
__attribute__((no_sanitize("coverage"), noinline)) static void
oracle_net(const ss_model_t *m, const int32_t raw[7], int64_t out[4], uint8_t *status)
{
    unsigned n_sat = 0;
    uint8_t st = 0;
    int64_t a[SS_MLP_MAX_WIDTH], b[SS_MLP_MAX_WIDTH];
    for (unsigned k = 0; k < m->layers[0].n_in; k++) {
        if (k >= m->n_inputs) {
            a[k] = 0;
            continue;
        }
        if (raw[k] < m->in_min[k] || raw[k] > m->in_max[k]) {
            st |= SS_MLP_STATUS_OUT_OF_REGION;
        }
        a[k] = (int64_t)sat16(
            rshift_round(((i128)raw[k] - m->in_offset[k]) * m->in_mult[k], m->in_shift[k]), &n_sat);
    }
    for (unsigned l = 0; l < m->n_layers; l++) {
        const ss_dense_t *d = &m->layers[l];
        for (unsigned o = 0; o < d->n_out; o++) {
            int64_t acc = d->bias[o]; /* |acc| < 2^47: int64 holds any row exactly */
            for (unsigned i = 0; i < d->n_in; i++) {
                acc += d->weights[o * d->n_in + i] * a[i];
            }
            SS_FUZZ_CHECK(acc >= INT32_MIN && acc <= INT32_MAX, "layer %u row %u overflows int32",
                          l, o);
            const i128 y = sat16(rshift_round((i128)acc * d->mult, d->shift), &n_sat);
            b[o] = (d->relu && y < 0) ? 0 : (int64_t)y;
        }
        memcpy(a, b, sizeof a);
    }
    for (unsigned k = 0; k < m->layers[m->n_layers - 1u].n_out; k++) {
        const i128 lo = (k % 2u == 0u) ? -32768 : 0;
        const i128 hi = (k % 2u == 0u) ? 32767 : 65535;
        i128 v = rshift_round((i128)a[k] * m->out_mult[k], m->out_shift[k]) + m->out_offset[k];
        if (v < lo || v > hi) {
            v = v < lo ? lo : hi;
            n_sat++;
        }
        out[k] = (int64_t)v;
    }
    for (unsigned k = 0; m->state_check != 0u && k < 2u; k++) {
        if (out[k] < m->state_min[k] || out[k] > m->state_max[k]) {
            st |= SS_MLP_STATUS_OUT_OF_REGION;
        }
    }
    *status = (uint8_t)(st | (n_sat ? SS_MLP_STATUS_SATURATED : 0u));
}

/* The network, then its consistency check against the limit (docs/fixedpoint.md). */
static void oracle(const ss_model_t *m, const int32_t raw[7], int64_t out[4], uint8_t *status)
{
    oracle_net(m, raw, out, status);
    if (m->check != NULL) {
        int64_t r[4];
        uint8_t ignored;
        oracle_net(m->check, raw, r, &ignored);
        if (r[0] > m->check_limit_us || r[0] < -(int64_t)m->check_limit_us) {
            *status |= SS_MLP_STATUS_INCONSISTENT;
        }
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    ss_fuzz_in_t in = {data, size, 0};
    const ss_model_t *m = (ss_fuzz_take(&in, 1) & 1u) ? &ss_model_four_input : &ss_model_default;
    int32_t raw[7];
    for (unsigned k = 0; k < 7u; k++) {
        const uint32_t u = ss_fuzz_take(&in, 4);
        memcpy(&raw[k], &u, sizeof u);
    }
    int32_t out[4];
    uint8_t st = 0xFFu;
    SS_FUZZ_CHECK(ss_mlp_infer(m, raw, out, &st) == 0, "infer refused a valid call");

    int64_t want[4];
    uint8_t want_st;
    oracle(m, raw, want, &want_st);
    SS_FUZZ_CHECK((st & ~(SS_MLP_STATUS_OUT_OF_REGION | SS_MLP_STATUS_SATURATED |
                          SS_MLP_STATUS_INCONSISTENT)) == 0u,
                  "status 0x%x", st);
    SS_FUZZ_CHECK(st == want_st, "status 0x%x, docs/fixedpoint.md gives 0x%x", st, want_st);
    for (unsigned k = 0; k < 4u; k++) {
        const int32_t lo = (k % 2u == 0u) ? SS_MLP_XDOT_RAW_MIN : SS_MLP_Y_RAW_MIN;
        const int32_t hi = (k % 2u == 0u) ? SS_MLP_XDOT_RAW_MAX : SS_MLP_Y_RAW_MAX;
        SS_FUZZ_CHECK(out[k] >= lo && out[k] <= hi, "output %u = %d outside the DBC range", k,
                      (int)out[k]);
        SS_FUZZ_CHECK(out[k] == want[k], "output %u = %d, docs/fixedpoint.md gives %lld", k,
                      (int)out[k], (long long)want[k]);
    }
    return 0;
}
