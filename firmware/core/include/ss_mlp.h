/* Fixed-point MLP engine. The arithmetic is docs/fixedpoint.md, to the bit; the Python integer
 * reference (model_export/fixedpoint/qref.py) reproduces it. */
#ifndef SS_MLP_H
#define SS_MLP_H

#include <stdbool.h>
#include <stdint.h>

#include "slipsense.h" /* the codec generated from the DBC: its VAL_ tables */

#ifdef __cplusplus
extern "C" {
#endif

/* Widest layer (n_in or n_out) the engine runs; sizes the two static activation buffers. */
#define SS_MLP_MAX_WIDTH   128u
/* Most layers a model may have. */
#define SS_MLP_MAX_LAYERS  8u
/* Raw inputs a model may use: the first 4 (t_flight, t_stance, phi_td, leg_length_td) or all 7
 * (plus t_stance_prev, phi_td_prev, leg_length_td_prev); see docs/fixedpoint.md. */
#define SS_MLP_MAX_INPUTS  7u
/* A switch-noise network's raw inputs: two consecutive windows, window i's seven, then window
 * i-1's t_flight, t_stance_prev, phi_td_prev, leg_length_td_prev (ss_innovation.h). */
#define SS_MLP_PAIR_INPUTS 11u
/* Entries of a descriptor's in_* arrays: room for the widest network. */
#define SS_MLP_INPUT_SLOTS 12u
#define SS_MLP_N_OUTPUTS   4u /* an estimator's outputs; a consistency check has 1 */

/* Status bits, the same values as APEX_ESTIMATE.Status in host/protocol/slipsense.dbc. */
/* (the values of the DBC's VAL_ table, generated in slipsense.h) */
#define SS_MLP_STATUS_OUT_OF_REGION SLIPSENSE_APEX_ESTIMATE_STATUS_OUT_OF_REGION_CHOICE
#define SS_MLP_STATUS_SATURATED     SLIPSENSE_APEX_ESTIMATE_STATUS_SATURATED_CHOICE
#define SS_MLP_STATUS_INCONSISTENT  SLIPSENSE_APEX_ESTIMATE_STATUS_INCONSISTENT_CHOICE

/* Raw output ranges: the DBC signals Xdot/XdotNext (int16) and Y/YNext (uint16). */
#define SS_MLP_XDOT_RAW_MIN (-32768)
#define SS_MLP_XDOT_RAW_MAX 32767
#define SS_MLP_Y_RAW_MIN    0
#define SS_MLP_Y_RAW_MAX    65535

typedef struct {
    uint16_t n_in, n_out;
    const int16_t *weights; /* n_out * n_in, row-major */
    const int32_t *bias;    /* n_out */
    int32_t mult;
    uint8_t shift;
    uint8_t relu; /* 1: ReLU after saturation */
} ss_dense_t;

typedef struct ss_model_s {
    uint16_t model_id; /* from the weights; NODE_STATUS.ModelId */
    uint8_t n_inputs;  /* 4 or 7 raw inputs; a switch-noise network SS_MLP_PAIR_INPUTS */
    uint8_t n_layers;
    const ss_dense_t *layers;
    int32_t in_offset[SS_MLP_INPUT_SLOTS], in_mult[SS_MLP_INPUT_SLOTS];
    uint8_t in_shift[SS_MLP_INPUT_SLOTS];
    int32_t in_min[SS_MLP_INPUT_SLOTS], in_max[SS_MLP_INPUT_SLOTS];
    int32_t out_offset[4], out_mult[4];
    uint8_t out_shift[4];
    /* The trained state range of the apex estimate (outputs 0 and 1, xdot_i and y_i, in CAN raw
     * units, a margin included): an estimate outside it sets SS_MLP_STATUS_OUT_OF_REGION, as an
     * input outside [in_min, in_max] does, because the network was never taught there.
     * state_check 0: no such check (a check or self-calibration network, a hand-made model). */
    uint8_t state_check;
    int32_t state_min[2], state_max[2];
    /* Optional consistency check (NULL: none): a 7-input, 1-output model whose output is the
     * residual of the over-determined history inputs in microseconds (0 on every input the SLIP
     * can produce). |residual| > check_limit_us sets SS_MLP_STATUS_INCONSISTENT; the check's
     * own status bits are not reported. */
    const struct ss_model_s *check;
    int32_t check_limit_us;
    /* Two-window check (0: none): the node sets SS_MLP_STATUS_INCONSISTENT on a stride whose y
     * estimate (output 1) differs from the previous consecutive stride's y_next (output 3) by
     * more than the limit, in y raw units (0.0001 m); ss_innovation.h. innovation_limit_raw is
     * the limit for the card's switch and the most it ever is: 0..INT32_MAX, and 0 on a check or
     * self-calibration network. */
    int32_t innovation_limit_raw;
    int32_t innovation_floor_raw;  /* 0: the limit stays innovation_limit_raw (nothing learned);
                                      else 1..innovation_limit_raw, the learned limit's lower
                                      bound (a cleaner switch than the card's tightens it) */
    uint16_t innovation_gain_q8;   /* the learned limit is this x the learned mean |d|, Q8
                                      (256 = 1.0): 256..4096 with a floor, 0 without */
    uint8_t innovation_rate_shift; /* the learned mean moves 1/2^shift of the way to each new
                                      |d|: 1..8 with a floor, 0 without */
    /* Self-calibration of the switch's timing bias (ss_selfcal.h). selfcal_net (NULL: none) is
     * a 7-input, 1-output model whose output is the bias sum still left in its inputs, in
     * microseconds; the node runs it after a stride's estimate frames are out, so it is not
     * part of the liftoff-to-estimate time. */
    const struct ss_model_s *selfcal_net;
    uint16_t selfcal_window;       /* 0: the model cannot self-calibrate; else the most strides
                                      averaged, 1..1024 */
    int32_t selfcal_clip_us;       /* an innovation with |e| > this does not update the filter,
                                      1..32767 */
    int32_t selfcal_noise_us;      /* per-stride std of the innovation, 0..32767: the reported
                                      uncertainty */
    int32_t selfcal_deadband_us;   /* 0..32767: the bias network's own error at a steady gait; a
                                      learned deviation within sqrt(var + deadband^2) is not
                                      applied (ss_selfcal_applied_q8) */
    int32_t selfcal_corner_raw[2]; /* {Xdot 0.001 m/s, Y 0.0001 m}: a stride whose estimate lies
                                      below both does not teach the filter, the corner of the
                                      state range where the bias network errs (1..32767,
                                      1..65535); {0, 0}: every estimate teaches
                                      (ss_selfcal_learnable) */
    /* Switch-noise network (NULL: none; ss_innovation.h): an SS_MLP_PAIR_INPUTS-input, 1-output
     * model of two consecutive windows whose output is the residual of their durations that no
     * ground step moves, in microseconds. With it, |residual| x noise_scale_q16 / 2^16 (Y raw
     * units) teaches the learned two-window limit in place of |d|; it needs a floor. */
    const struct ss_model_s *noise_net;
    uint32_t noise_scale_q16; /* 1..INT32_MAX with a noise_net, 0 without */
} ss_model_t;

/* Largest innovation_limit_raw of a model that learns its limit (52 m): limit << 12 fits a
 * uint32_t, so the start is a 32-bit division (no 64-bit division routine in the image), and
 * the learned mean x 16 (at most limit x 16) fits int32 with room to spare. */
#define SS_MODEL_INNOVATION_LEARN_MAX_RAW (1 << 19)

#define SS_MODEL_SELFCAL_MAX_WINDOW 1024u
#define SS_MODEL_SELFCAL_MAX_US     32767 /* largest clip, noise and deadband */

/* Result of ss_model_check(): 0 when the model can run, else the first problem found. */
typedef enum {
    SS_MODEL_OK = 0,
    SS_MODEL_ERR_NULL = -1,         /* model, layers, weights or bias pointer is NULL */
    SS_MODEL_ERR_N_INPUTS = -2,     /* n_inputs is not 4 or 7 (a switch-noise network: 11), or
                                       exceeds the first n_in */
    SS_MODEL_ERR_N_LAYERS = -3,     /* 0 or more than SS_MLP_MAX_LAYERS layers */
    SS_MODEL_ERR_WIDTH = -4,        /* n_in or n_out 0 or above SS_MLP_MAX_WIDTH */
    SS_MODEL_ERR_ODD_N_IN = -5,     /* n_in not even */
    SS_MODEL_ERR_CHAIN = -6,        /* n_in of a layer differs from n_out of the one before */
    SS_MODEL_ERR_N_OUTPUTS = -7,    /* last layer: not 4 outputs (a check: not 1) */
    SS_MODEL_ERR_REQUANT = -8,      /* a layer's mult <= 0, shift outside 1..62, relu not 0/1 */
    SS_MODEL_ERR_LAST_RELU = -9,    /* the last layer has a ReLU */
    SS_MODEL_ERR_OVERFLOW = -10,    /* a row breaks |b| + 32768 * sum|W| <= 2^31 - 1 */
    SS_MODEL_ERR_IN_SCALING = -11,  /* an input shift outside 1..62, or in_min > in_max */
    SS_MODEL_ERR_OUT_SCALING = -12, /* an output shift outside 1..62 */
    SS_MODEL_ERR_CHECK = -13,       /* check: not 7 inputs, nested, or check_limit_us < 0 */
    SS_MODEL_ERR_SELFCAL = -14,     /* selfcal_window > 0 without a selfcal_net, window above 1024,
                                       clip outside 1..32767 or noise outside 0..32767 */
    SS_MODEL_ERR_STATE_RANGE = -15, /* state_check not 0/1, or set with state_min > state_max or
                                       on a network without 4 outputs */
    SS_MODEL_ERR_INNOVATION = -16,  /* innovation_limit_raw < 0; a floor outside
                                       0..innovation_limit_raw, or with a limit above
                                       SS_MODEL_INNOVATION_LEARN_MAX_RAW; gain or rate shift out
                                       of range for the floor; or any of them not 0 on a network
                                       without 4 outputs */
    SS_MODEL_ERR_NOISE = -17,       /* noise_net not SS_MLP_PAIR_INPUTS inputs or nested, without
                                       a floor, or noise_scale_q16 outside 1..INT32_MAX (0
                                       without a noise_net) */
} ss_model_status_t;

/* Validate a descriptor once at start-up (the firmware refuses to run a model that fails). */
ss_model_status_t ss_model_check(const ss_model_t *model);

/* Human-readable name of a check result, for logs and test messages. */
const char *ss_model_status_str(ss_model_status_t status);

/**
 * One dense layer, q15 activations: y = relu?(sat16(rshift_round(b + W x, mult, shift))).
 *
 * @param[in]  layer  descriptor; n_in even, 2 <= n_in <= SS_MLP_MAX_WIDTH,
 *                    1 <= n_out <= SS_MLP_MAX_WIDTH; weights int16 [n_out][n_in] row-major,
 *                    any alignment (the M4 kernel needs word-aligned arrays, _Alignas(4)),
 *                    bias int32 [n_out] in the accumulator's scale, mult int32 in
 *                    1..2^31-1, shift 1..62, relu 0/1; every row meets the
 *                    no-overflow bound (ss_model_check), so the int32 accumulator never wraps.
 * @param[in]  x      int16 [n_in], any value in [-32768, 32767]; 4-byte aligned on the DSP path
 *                    (the engine's buffers are).
 * @param[out] y      int16 [n_out]; must not overlap x.
 * @return            the number of outputs whose sat16 changed the value (0 when none).
 *
 * On a Cortex-M4 (__ARM_FEATURE_DSP) this is the SMLAD kernel: two output rows per pass, 8
 * inputs per loop turn read with LDRD (four int16 per load): 16 instructions per 16 MACs; then
 * requantization without branches (SMLAL, ASR, SSAT, the ReLU as a floor), about 16
 * instructions per row. It covers layers with shift >= 32 (CMSIS-NN's normalised multipliers,
 * what the exporter writes) and word-aligned weights; other layers, every layer elsewhere, and
 * all layers with SS_MLP_PORTABLE defined run the portable C kernel. Both give the same bits (no
 * accumulator overflow is possible).
 */
uint32_t ss_dense_q15(const ss_dense_t *layer, const int16_t *x, int16_t *y);

/* The portable C kernel, always built: the reference the DSP kernel is tested against. Same
 * contract as ss_dense_q15. */
uint32_t ss_dense_q15_portable(const ss_dense_t *layer, const int16_t *x, int16_t *y);

/**
 * Run the model on raw bus-unit inputs.
 *
 * @param[in]  model   a descriptor that passed ss_model_check.
 * @param[in]  raw_in  int32 [model->n_inputs], docs/fixedpoint.md order and units (us, 1e-4 rad,
 *                     1e-4 m); any int32 value is safe.
 * @param[out] out_raw int32 [4]: xdot_i, y_i (apex i), xdot_next, y_next, in CAN raw units
 *                     (0.001 m/s, 0.0001 m), clamped to the DBC signal ranges.
 * @param[out] status  SS_MLP_STATUS_* bits (OUT_OF_REGION: an input outside the trained box or
 *                     the apex estimate outside the trained state range; SATURATED; and
 *                     INCONSISTENT when the model has a check that fires); 0 when clean.
 * @return 0, or -1 when a pointer is NULL (nothing written).
 *
 * A model with a check runs it after the estimate, on the same raw inputs. A check model run on
 * its own writes one output, the residual in microseconds clamped to the int16 range.
 * Uses two static activation buffers: call from one context only (the main loop).
 */
int ss_mlp_infer(const ss_model_t *model, const int32_t raw_in[], int32_t out_raw[4],
                 uint8_t *status);

/**
 * Run one network on raw inputs, without its consistency check.
 *
 * @param[in]  model   a descriptor that passed ss_model_check (an estimator or a check model).
 * @param[in]  raw_in  int32 [model->n_inputs], as for ss_mlp_infer.
 * @param[out] out_raw int32 [n_out of the last layer]: 4 for an estimator (as ss_mlp_infer),
 *                     1 for a check model (its output in microseconds, clamped to int16).
 * @param[out] status  OUT_OF_REGION and SATURATED bits of this network alone.
 * @return 0, or -1 when a pointer is NULL (nothing written).
 */
int ss_mlp_infer_network(const ss_model_t *model, const int32_t raw_in[], int32_t out_raw[],
                         uint8_t *status);

/* Multiply-accumulates per inference (sum of n_in * n_out, the check's included), for
 * benchmarks. */
uint32_t ss_mlp_macs(const ss_model_t *model);

#ifdef __cplusplus
}
#endif

#endif /* SS_MLP_H */
