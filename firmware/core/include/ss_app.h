/* The slipsense node application, hardware independent.
 *
 * A port (STM32F4, POSIX SIL node) provides a non-blocking CAN send function and calls:
 *   ss_app_on_edge    from the capture ISR, with the hardware timestamp (only pushes to a ring);
 *   ss_app_on_can_rx  for each received frame (main loop context); an accepted
 *                     TIMING_BIAS_COMMAND is answered with TIMING_BIAS from here;
 *   ss_app_poll       from the main loop with the current time: turns edges into strides, runs
 *                     the estimator at each liftoff (APEX_ESTIMATE, APEX_PREDICTION,
 *                     TIMING_BIAS, PHASE_TIMING), sends NODE_STATUS + NODE_COUNTERS +
 *                     NODE_RX + NODE_IDENTITY every heartbeat period and checks for a stuck
 *                     switch;
 *   ss_app_set_rx_lost with the frames its receive path lost (FIFO overrun, a full ring, the
 *                     kernel's drops), before ss_app_poll.
 * All times are microseconds of one 32-bit wrapping clock. Frames are packed with the codec
 * generated from host/protocol/slipsense.dbc (firmware/gen/slipsense.h). */
#ifndef SS_APP_H
#define SS_APP_H

#include <stdbool.h>
#include <stdint.h>

#include "ss_can.h"
#include "ss_contact.h"
#include "ss_innovation.h"
#include "ss_mlp.h"
#include "ss_ring.h"
#include "ss_selfcal.h"

#ifdef __cplusplus
extern "C" {
#endif

/* APEX_ESTIMATE.Status bits besides the model's (SS_MLP_STATUS_OUT_OF_REGION 1, SATURATED 32). */
/* (the values of the DBC's VAL_ table, generated in slipsense.h) */
#define SS_STATUS_DEBOUNCE  SLIPSENSE_APEX_ESTIMATE_STATUS_DEBOUNCE_CHOICE      /* edge rejected */
#define SS_STATUS_MISSING   SLIPSENSE_APEX_ESTIMATE_STATUS_MISSING_EDGE_CHOICE  /* resynchronised */
#define SS_STATUS_STALE_CMD SLIPSENSE_APEX_ESTIMATE_STATUS_STALE_COMMAND_CHOICE /* last command */
#define SS_STATUS_NO_CMD    SLIPSENSE_APEX_ESTIMATE_STATUS_NO_COMMAND_CHOICE   /* default command */
#define SS_STATUS_STUCK     SLIPSENSE_APEX_ESTIMATE_STATUS_STUCK_SWITCH_CHOICE /* timeout fired */

/* NODE_STATUS.State */
#define SS_STATE_BOOTING SLIPSENSE_NODE_STATUS_STATE_BOOTING_CHOICE
#define SS_STATE_WAITING SLIPSENSE_NODE_STATUS_STATE_WAITING_CHOICE /* no stride yet */
#define SS_STATE_RUNNING SLIPSENSE_NODE_STATUS_STATE_RUNNING_CHOICE
/* model rejected, or stuck switch */
#define SS_STATE_FAULT   SLIPSENSE_NODE_STATUS_STATE_FAULT_CHOICE

#define SS_APP_DEFAULT_HEARTBEAT_US 100000u /* 10 Hz */
#define SS_APP_ERR_CONFIG           (-100)
/* Longest stuck timeout: the 32-bit clock tells "later" from "earlier" only within 2^31 us, so
 * the timeout must leave a window (timeout, 2^31) for a poll to see the gap; at 2^31 - 1 there
 * was none and the stuck switch was never detected (found by firmware/fuzz/fuzz_contact). */
#define SS_APP_MAX_STUCK_TIMEOUT_US 0x40000000u
#define SS_APP_N_TX                 8u /* frames the node sends, each with its own alive counter */

/* The firmware version sent in NODE_IDENTITY: firmware/CMakeLists.txt defines these from the
 * version line of pyproject.toml; a build that does not reports 0.0.0. */
#ifndef SS_FW_VERSION_MAJOR
#define SS_FW_VERSION_MAJOR 0
#endif
#ifndef SS_FW_VERSION_MINOR
#define SS_FW_VERSION_MINOR 0
#endif
#ifndef SS_FW_VERSION_PATCH
#define SS_FW_VERSION_PATCH 0
#endif

typedef struct {
    ss_can_send_fn send;
    void *send_ctx;
    uint32_t debounce_us;            /* minimum phase duration, e.g. 5000 */
    uint32_t stuck_timeout_us;       /* longest flight or stance, e.g. 2000000; <= 2^30 */
    uint32_t heartbeat_period_us;    /* SS_APP_DEFAULT_HEARTBEAT_US */
    uint8_t boot_id;                 /* drawn at each boot (NODE_STATUS.BootId) */
    uint16_t default_phi_raw;        /* command used until the first LEG_COMMAND, 1e-4 rad */
    uint16_t default_leg_length_raw; /* 1e-4 m */
    uint16_t leg_length_max_raw;     /* the robot's free leg length L, 1e-4 m: longest command */
    int32_t timing_bias_us;          /* configured bias sum: the start value, or the fixed one;
                                within +-SS_SELFCAL_MAX_BIAS_US */
    bool timing_bias_frozen;         /* start frozen: apply timing_bias_us, learn only when told */
    uint16_t robot_hash;             /* the robot the linked model was exported for
                                (NODE_IDENTITY.RobotHash), 0 unknown */
    int32_t timing_bias_floor_us;    /* a learned bias sum below this sets
                                TIMING_BIAS.Implausible (0: no check); within
                                -SS_SELFCAL_MAX_BIAS_US..0 */
} ss_app_config_t;

/* Event counters since boot (sent modulo 256 in NODE_COUNTERS). */
typedef struct {
    uint32_t cmd_rejected;
    uint32_t out_of_region;
    uint32_t rx_unknown;
    uint32_t tx_dropped;
    uint32_t cmd_accepted; /* LEG_COMMAND */
    uint32_t estimates;
    uint32_t bias_cmd_accepted; /* TIMING_BIAS_COMMAND */
} ss_app_counters_t;

typedef struct {
    uint16_t phi_raw;
    uint16_t leg_length_raw;
} ss_leg_cmd_t;

/* Result of ss_app_on_can_rx. */
typedef enum {
    SS_RX_ACCEPTED = 0, /* a valid LEG_COMMAND (now the active command) or TIMING_BIAS_COMMAND
                           (acted on and answered) */
    SS_RX_REJECTED,     /* one of those that failed a check (counted in CmdRejected) */
    SS_RX_IGNORED,      /* a frame of the DBC the node does not consume (e.g. another node's) */
    SS_RX_UNKNOWN,      /* an identifier not in the DBC (counted in RxUnknown) */
} ss_rx_result_t;

typedef struct {
    const ss_model_t *model;
    ss_app_config_t cfg;
    bool model_ok;
    int init_status; /* 0, SS_APP_ERR_CONFIG, or the ss_model_status_t of the model */
    ss_ring_t ring;
    ss_contact_t contact;
    uint32_t ring_overflows_seen;

    /* leg commands */
    ss_leg_cmd_t active; /* the latest accepted command (or the default) */
    bool have_cmd;       /* a command was accepted since boot */
    bool cmd_fresh;      /* accepted since the last touchdown */
    bool have_counter;
    uint8_t last_counter;
    bool have_outside;       /* the last checked command had a counter outside the window */
    uint8_t outside_counter; /* its counter: the next one after it re-synchronises */
    ss_leg_cmd_t td_cmd;     /* the command active at the current stance's touchdown */
    uint8_t td_cmd_status;   /* SS_STATUS_STALE_CMD / SS_STATUS_NO_CMD for it */

    /* the previous emitted stride, for a 7-input model */
    bool prev_valid;
    uint32_t prev_t_lo_us; /* its liftoff: the next stride continues it if it starts there */
    uint32_t prev_t_stance_us;
    ss_leg_cmd_t prev_cmd;
    uint8_t prev_cmd_status; /* td_cmd_status of the previous stride */
    uint8_t pending_status;  /* stride status bits of strides sent without an estimate */
    bool prev_estimated;     /* the previous stride got estimate frames */
    int32_t prev_y_next_raw; /* their y_next (output 3), for the two-window check */
    bool prev_in_region;     /* and they were inside the trained region: the pair may teach */
    int32_t prev_raw[SS_MLP_MAX_INPUTS]; /* its raw inputs, for the switch-noise network */
    /* the two-window limit learned from this node's switch: kept across gaps (the switch is the
     * same), reset by init only */
    ss_innovation_t innovation;

    /* timing-bias self-calibration */
    ss_selfcal_t selfcal;
    uint8_t bias_stride; /* the last estimated stride (TIMING_BIAS.Stride) */
    bool have_bias_counter;
    uint8_t bias_counter; /* of the last accepted TIMING_BIAS_COMMAND */

    /* clock, heartbeat */
    bool started;
    uint32_t last_now_us;
    uint32_t uptime_ms;
    uint32_t uptime_rem_us;
    uint32_t next_heartbeat_us;

    uint8_t tx_counter[SS_APP_N_TX]; /* alive counters: estimate, prediction, timing, status,
                                        counters, bias, rx, identity */
    ss_app_counters_t counters;
    uint32_t rx_lost; /* the port's receive losses since boot (NODE_RX.RxLost) */
    uint8_t state;
} ss_app_t;

/* Defaults: debounce 5 ms, stuck timeout 2 s, heartbeat 100 ms, boot id 0, default command
 * phi 1.9 rad / leg length 1.0 m, L = 1.0 m, timing bias 0 and learning, robot hash 0
 * (unknown), timing-bias floor 0 (no check); send must still be set. */
void ss_app_config_defaults(ss_app_config_t *cfg);

/* true: ready. false: the config is bad (NULL send, zero heartbeat period, stuck timeout > 2^30,
 * |timing_bias_us| > SS_SELFCAL_MAX_BIAS_US, timing_bias_floor_us above 0 or below
 * -SS_SELFCAL_MAX_BIAS_US; the node stays silent) or the model fails
 * ss_model_check (the node runs in FAULT state: heartbeats only, no estimates, TIMING_BIAS
 * answers in state unavailable); app->init_status says which. */
bool ss_app_init(ss_app_t *app, const ss_model_t *model, const ss_app_config_t *cfg);

/* ISR safe: pushes the edge to the ring (false: ring full, the edge is lost and counted). */
bool ss_app_on_edge(ss_app_t *app, uint32_t t_us, bool closed);

/* Main loop: one received frame. Never crashes on any content (len > 8 is rejected). */
ss_rx_result_t ss_app_on_can_rx(ss_app_t *app, const ss_can_frame_t *frame);

/* Main loop: the frames the port's receive path lost since boot (a running total, wrapping
 * modulo 2^32), sent in the next NODE_RX. */
void ss_app_set_rx_lost(ss_app_t *app, uint32_t lost);

/* Main loop: all periodic work at time now_us. */
void ss_app_poll(ss_app_t *app, uint32_t now_us);

#ifdef __cplusplus
}
#endif

#endif /* SS_APP_H */
