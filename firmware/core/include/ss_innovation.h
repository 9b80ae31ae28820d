/* The two-window check of consecutive strides i-1 and i, with a limit learned from the switch.
 *
 * Window i-1's y_next (output 3) predicts apex i, window i's y (output 1) estimates it; on flat
 * ground they agree to the network's precision and the switch's timing jitter, a terrain step
 * between the two stances moves the estimate and not the prediction. |d| = |y - y_prev_next|
 * above the limit sets SS_MLP_STATUS_INCONSISTENT.
 *
 * The model's innovation_limit_raw is set for the card's switch. A model with a floor
 * (innovation_floor_raw > 0) also learns the mean |d| its own switch gives and uses gain x that
 * mean, clamped to [floor, innovation_limit_raw]: it starts at innovation_limit_raw, so a node
 * never flags more than with the card's switch until it has seen cleaner strides. The update
 * takes |d| clipped at the limit, so a terrain step moves the mean by at most one limit's worth,
 * and only from a pair whose estimates both lie inside the trained region.
 * A model with a switch-noise network (ss_model_t.noise_net) teaches the mean with what that
 * network reads in the pair's raw inputs instead of |d| (ss_innovation_pair_noise,
 * ss_innovation_noise_taught): a ground step moves |d|, not that residual, so steps at every
 * touchdown do not hold the limit at the card's while a clean switch tightens it.
 * Integer only, reproduced bit for bit by the Python reference (model_export/fixedpoint/qref.py:
 * innovation_start, innovation_limit_now, innovation_step, noise_taught). */
#ifndef SS_INNOVATION_H
#define SS_INNOVATION_H

#include <stdbool.h>
#include <stdint.h>

#include "ss_mlp.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    int32_t mean_q4; /* learned mean |d| x 16, Y raw units (0.0001 m); 0 when nothing is learned */
} ss_innovation_t;

/* Start from the card's switch: mean_q4 = (innovation_limit_raw << 12) / innovation_gain_q8 rounded up, so
 * the first limit is innovation_limit_raw; 0 for a NULL model, no limit or no floor. The model
 * passed ss_model_check. */
void ss_innovation_init(ss_innovation_t *t, const ss_model_t *model);

/* The limit the next stride is checked against, Y raw units: 0 (no check) for a NULL model or
 * innovation_limit_raw <= 0; innovation_limit_raw without a floor; else
 * (mean_q4 * innovation_gain_q8) >> 12 clamped to [innovation_floor_raw, innovation_limit_raw]. */
int32_t ss_innovation_limit(const ss_innovation_t *t, const ss_model_t *model);

/**
 * One pair of consecutive, both estimated strides.
 *
 * @param[in,out] t                the learned state (ss_innovation_init).
 * @param[in]     model            a descriptor that passed ss_model_check, or NULL.
 * @param[in]     y_prev_next_raw  out_raw[3] of stride i-1 (0.0001 m).
 * @param[in]     y_raw            out_raw[1] of stride i (0.0001 m).
 * @param[in]     learn            whether the pair teaches the limit: false where either
 *                                 estimate lies outside the trained region (its |d| says more
 *                                 about the network than about the switch).
 * @param[in]     noise_us         the pair's switch-noise residual (ss_innovation_pair_noise),
 *                                 what a model with a noise_net learns from; unused without.
 * @return SS_MLP_STATUS_INCONSISTENT when |y_raw - y_prev_next_raw| (exact for every int32 pair)
 *         is above ss_innovation_limit before this stride's update, else 0; 0 and no update for a
 *         NULL model or innovation_limit_raw <= 0.
 * With a floor and `learn`, the mean then moves 1/2^innovation_rate_shift of the way to
 * 16 x min(taught, limit), the step truncated toward zero; taught is |d|, or with a noise_net
 * ss_innovation_noise_taught(model, noise_us).
 */
uint8_t ss_innovation_step(ss_innovation_t *t, const ss_model_t *model, int32_t y_prev_next_raw,
                           int32_t y_raw, bool learn, int32_t noise_us);

/* ss_innovation_step in two halves, so that the switch-noise network can run after the stride's
 * estimate frames are out: ss_innovation_flag decides on the limit in force (the step's return
 * value, nothing learned), then ss_innovation_learn makes the step's update, teaching
 * ss_innovation_noise_taught(model, noise_us) in place of |d| when the model has a noise_net
 * (noise_us is unused without one). Both halves with the same arguments are
 * ss_innovation_step. */
uint8_t ss_innovation_flag(const ss_innovation_t *t, const ss_model_t *model,
                           int32_t y_prev_next_raw, int32_t y_raw);
void ss_innovation_learn(ss_innovation_t *t, const ss_model_t *model, int32_t y_prev_next_raw,
                         int32_t y_raw, bool learn, int32_t noise_us);

/* The switch-noise residual (us) of consecutive windows i-1 and i from their raw inputs
 * (ss_mlp_infer order, SS_MLP_MAX_INPUTS each): window i's seven, then window i-1's t_flight,
 * t_stance_prev, phi_td_prev and leg_length_td_prev. 0 for a NULL model or one without a
 * noise_net. */
int32_t ss_innovation_pair_noise(const ss_model_t *model, const int32_t prev_raw[],
                                 const int32_t raw[]);

/* What a switch-noise residual teaches the mean, Y raw units: |noise_us| x noise_scale_q16 >>
 * 16, saturated at INT32_MAX. */
int32_t ss_innovation_noise_taught(const ss_model_t *model, int32_t noise_us);

#ifdef __cplusplus
}
#endif

#endif /* SS_INNOVATION_H */
