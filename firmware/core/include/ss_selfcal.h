/* Online self-calibration of the foot switch's timing bias.
 *
 * A force-threshold switch sees touchdown late and liftoff early. Only their sum b changes the
 * measured durations: T_s = true - b, T_f = true + b (T_s,i and T_s,i-1 alike). The node corrects
 * every stride's durations by its estimate of b; for a model that can self-calibrate
 * (ss_model_t.selfcal_window > 0) the bias network (ss_model_t.selfcal_net) gives the bias
 * still left in the corrected inputs (the innovation e, us), and a running average of the
 * per-stride measurements (at most selfcal_window strides) refines the estimate after each
 * stride's estimate is out. The correction applied is the learned average shrunk towards the
 * configured bias by its own uncertainty: a deviation within one standard deviation, widened by
 * the bias network's own error at a steady gait (the model's deadband), is not applied, a larger
 * one loses var / deviation (ss_selfcal_bias_us). The arithmetic is integer
 * only and reproduced bit for bit by the Python reference (model_export/fixedpoint/qselfcal.py). */
#ifndef SS_SELFCAL_H
#define SS_SELFCAL_H

#include <stdbool.h>
#include <stdint.h>

#include "slipsense.h" /* TIMING_BIAS.State: the DBC's VAL_ table */
#include "ss_mlp.h"

#ifdef __cplusplus
extern "C" {
#endif

#define SS_SELFCAL_MAX_BIAS_US 20000 /* the estimate is clamped to +-this */
/* Once the filter holds an estimate, a measurement more than SS_SELFCAL_GATE_SIGMAS per-stride
 * noises away from the average is an outlier (a jitter burst, a terrain step) and is left out, unless
 * SS_SELFCAL_REACQUIRE of them come in a row: then the bias itself has moved (another switch),
 * and the average starts again from that stride. */
#define SS_SELFCAL_GATE_SIGMAS 4
#define SS_SELFCAL_REACQUIRE   8u
#define SS_SELFCAL_STD_UNKNOWN 0xFFFFu /* TIMING_BIAS.BiasStd before any stride is averaged */
#define SS_SELFCAL_STD_MAX     0xFFFEu /* largest known BiasStd */

/* TIMING_BIAS.State */
#define SS_SELFCAL_UNAVAILABLE SLIPSENSE_TIMING_BIAS_STATE_UNAVAILABLE_CHOICE
#define SS_SELFCAL_LEARNING    SLIPSENSE_TIMING_BIAS_STATE_LEARNING_CHOICE
#define SS_SELFCAL_FROZEN      SLIPSENSE_TIMING_BIAS_STATE_FROZEN_CHOICE

typedef struct {
    int32_t bias_q8;    /* the average of the per-stride measurements of the bias sum, 1/256 us */
    int32_t prior_q8;   /* the configured bias (boot, reset or set): what learning shrinks to */
    int32_t initial_q8; /* what a reset returns to */
    uint16_t n;         /* strides in the average, 0..window */
    uint16_t window;    /* from the model (0: cannot learn) */
    int32_t clip_us, noise_us, deadband_us;
    uint8_t state;    /* SS_SELFCAL_UNAVAILABLE / LEARNING / FROZEN */
    uint8_t outliers; /* innovations beyond the gate in a row */
    uint32_t updates; /* strides that updated the average */
    uint32_t skipped; /* strides left out while learning */
} ss_selfcal_t;

/* Start from initial_us (clamped to +-SS_SELFCAL_MAX_BIAS_US), nothing averaged. UNAVAILABLE when
 * the model is NULL, has no check or selfcal_window is 0 (the configured bias is still applied);
 * else FROZEN if frozen, else LEARNING, with the model's window, clip, noise and deadband (the
 * last three clamped into ss_model_check's ranges). */
void ss_selfcal_init(ss_selfcal_t *c, const ss_model_t *model, int32_t initial_us, bool frozen);

/* The correction applied, in 1/256 us: d = bias_q8 - prior_q8 and var = noise_us^2 / n (integer
 * division; the squared BiasStd in us^2). prior_q8 when n is 0 or
 * d * d <= (var + deadband_us^2) * 65536, else prior_q8 + d - sign(d) * floor(var * 65536 / |d|):
 * a learned deviation from the configured bias is applied only beyond its own uncertainty and
 * the bias network's own error at a gait, and then to within var / |d|. */
int32_t ss_selfcal_applied_q8(const ss_selfcal_t *c);

/* The correction applied in whole microseconds: (ss_selfcal_applied_q8 + 128) >> 8, round half
 * up. TIMING_BIAS.BiasSum. */
int32_t ss_selfcal_bias_us(const ss_selfcal_t *c);

/* Its standard deviation, floor(sqrt(noise_us^2 / n)) capped at SS_SELFCAL_STD_MAX;
 * SS_SELFCAL_STD_UNKNOWN when n is 0. */
uint16_t ss_selfcal_std_us(const ss_selfcal_t *c);

/* out = raw with the current correction b (ss_selfcal_bias_us) taken out: out[0] = t_flight - b, out[1] = t_stance + b
 * and, for n_inputs 7, out[4] = t_stance_prev + b, each saturated to int32; the other inputs
 * copied. n_inputs above 7 is taken as 7. out may be raw. */
void ss_selfcal_correct(const ss_selfcal_t *c, uint8_t n_inputs, const int32_t raw[],
                        int32_t out[]);

/* One innovation e_us, measured on inputs corrected by b = ss_selfcal_bias_us: the stride
 * measures the bias sum as b + e_us, dev = (b + e_us) * 256 - bias_q8 away from the average.
 * While LEARNING and usable with |e_us| <= clip_us: if n > 0, noise_us > 0 and
 * |dev| > SS_SELFCAL_GATE_SIGMAS * noise_us * 256 it is an outlier, skipped unless it is the
 * SS_SELFCAL_REACQUIRE-th in a row (then n restarts at 0 and it is taken); a taken one clears the
 * outlier run, n = min(n + 1, window), bias_q8 += dev / n rounded half away from zero, clamped to
 * +-MAX * 256; returns true. Otherwise nothing changes but the skipped count (while LEARNING) and
 * the outlier run; returns false. */
bool ss_selfcal_update(ss_selfcal_t *c, int32_t e_us, bool usable);

/* The commands of TIMING_BIAS_COMMAND; none leaves UNAVAILABLE. */
void ss_selfcal_learn(ss_selfcal_t *c);  /* LEARNING, from the current estimate */
void ss_selfcal_freeze(ss_selfcal_t *c); /* FROZEN: applied, not updated */
void ss_selfcal_reset(ss_selfcal_t *c);  /* the initial estimate and prior, n = 0, LEARNING */
/* The estimate and the prior become us (clamped), n = 0, FROZEN; when UNAVAILABLE it is still the
 * correction applied. */
void ss_selfcal_set(ss_selfcal_t *c, int32_t us);

/**
 * A stride's estimate, the liftoff-to-estimate path (the node and ss_infer share it):
 * 1. the inputs corrected by the current estimate;
 * 2. with a check: e = the check on them; INCONSISTENT when |e| > check_limit_us;
 * 3. the estimator on them: out_raw and its status, plus INCONSISTENT.
 * The estimate does not change; ss_selfcal_observe() learns from the stride afterwards. With bias
 * 0 this is exactly ss_mlp_infer.
 *
 * @param[in]  raw     int32 [7] when the model has a check (the check reads all 7), else
 *                     [model->n_inputs]: docs/fixedpoint.md order, as measured.
 * @return 0, or -1 when a pointer is NULL (nothing written).
 */
int ss_selfcal_estimate(const ss_selfcal_t *c, const ss_model_t *model, const int32_t raw[],
                        int32_t out_raw[4], uint8_t *status);

/**
 * Learn from a stride once its estimate is out: the inputs corrected by the current estimate
 * (the one ss_selfcal_estimate used), e = model->selfcal_net on them, then
 * ss_selfcal_update(c, e, usable, the inputs inside the network's region and the estimate
 * outside the model's learn corner, ss_selfcal_learnable).
 *
 * @param[in]  raw      int32 [7], as measured (the bias network reads all 7).
 * @param[in]  est_raw  int32 [2 or more]: the stride's estimate (ss_selfcal_estimate's out_raw).
 * @param[in]  usable   the stride is clean enough to learn from.
 * @return whether the estimate was updated; false for NULL arguments, without a selfcal_net or
 *         unless LEARNING (nothing is run then).
 */
bool ss_selfcal_observe(ss_selfcal_t *c, const ss_model_t *model, const int32_t raw[],
                        const int32_t est_raw[], bool usable);

/**
 * Whether a stride with this estimate may teach the filter: not when it lies below both of the
 * model's selfcal_corner_raw (the corner of the state range where the bias network's own error
 * at a steady gait is larger than twice its deadband, and learning it would move the estimate
 * away from the truth). ss_selfcal_observe applies it.
 *
 * @param[in]  est_raw  int32 [2 or more]: the stride's Xdot and Y estimate (out_raw[0], [1]).
 * @return true unless the estimate lies in the corner; false for NULL arguments.
 */
bool ss_selfcal_learnable(const ss_model_t *model, const int32_t est_raw[]);

#ifdef __cplusplus
}
#endif

#endif /* SS_SELFCAL_H */
