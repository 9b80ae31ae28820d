/* The node application: edges -> strides -> estimate frames, leg commands, heartbeat. */
#include "ss_app.h"

#include <string.h>

#include "slipsense.h"
#include "ss_crc8.h"

enum {
    TX_ESTIMATE,
    TX_PREDICTION,
    TX_TIMING,
    TX_STATUS,
    TX_COUNTERS,
    TX_BIAS,
    TX_RX,
    TX_IDENTITY,
    TX_N
};
_Static_assert(TX_N == SS_APP_N_TX, "one alive counter per sent frame");
_Static_assert(SS_FW_VERSION_MAJOR <= 255 && SS_FW_VERSION_MINOR <= 255 &&
                   SS_FW_VERSION_PATCH <= 255,
               "NODE_IDENTITY has 8 bits per version part");
_Static_assert(SS_APP_DEFAULT_HEARTBEAT_US == SLIPSENSE_NODE_STATUS_CYCLE_TIME_MS * 1000u &&
                   SS_APP_DEFAULT_HEARTBEAT_US == SLIPSENSE_NODE_COUNTERS_CYCLE_TIME_MS * 1000u &&
                   SS_APP_DEFAULT_HEARTBEAT_US == SLIPSENSE_NODE_RX_CYCLE_TIME_MS * 1000u &&
                   SS_APP_DEFAULT_HEARTBEAT_US == SLIPSENSE_NODE_IDENTITY_CYCLE_TIME_MS * 1000u,
               "the heartbeat frames' GenMsgCycleTime in the DBC is the default heartbeat");

#define COUNTER_MASK        0x0Fu /* 4-bit alive counters */
#define COUNTER_MAX_ADVANCE 8u /* a LEG_COMMAND counter 1..8 ahead is new; 0 or behind is stale */
#define PHASE_TIMING_MAX    0xFFFFFFu /* TFlight/TStance are 24-bit */

static inline bool time_reached(uint32_t now, uint32_t deadline)
{
    return (uint32_t)(now - deadline) < 0x80000000u;
}

void ss_app_config_defaults(ss_app_config_t *cfg)
{
    memset(cfg, 0, sizeof *cfg);
    cfg->debounce_us = 5000u;
    cfg->stuck_timeout_us = 2000000u;
    cfg->heartbeat_period_us = SS_APP_DEFAULT_HEARTBEAT_US;
    cfg->default_phi_raw = 19000u;
    cfg->default_leg_length_raw = 10000u;
    cfg->leg_length_max_raw = 10000u;
}

bool ss_app_init(ss_app_t *app, const ss_model_t *model, const ss_app_config_t *cfg)
{
    memset(app, 0, sizeof *app);
    if (cfg == NULL || cfg->send == NULL || cfg->heartbeat_period_us == 0u ||
        cfg->stuck_timeout_us > SS_APP_MAX_STUCK_TIMEOUT_US ||
        cfg->timing_bias_us > SS_SELFCAL_MAX_BIAS_US ||
        cfg->timing_bias_us < -SS_SELFCAL_MAX_BIAS_US || cfg->timing_bias_floor_us > 0 ||
        cfg->timing_bias_floor_us < -SS_SELFCAL_MAX_BIAS_US) {
        app->state = SS_STATE_FAULT;
        app->init_status = SS_APP_ERR_CONFIG;
        return false;
    }
    app->cfg = *cfg;
    app->model = model;
    ss_ring_init(&app->ring);
    ss_contact_init(&app->contact, cfg->debounce_us, cfg->stuck_timeout_us);
    app->active.phi_raw = cfg->default_phi_raw;
    app->active.leg_length_raw = cfg->default_leg_length_raw;
    app->td_cmd = app->active;
    app->td_cmd_status = SS_STATUS_NO_CMD;
    app->prev_cmd_status = SS_STATUS_NO_CMD;
    const ss_model_status_t st = ss_model_check(model);
    app->model_ok = (st == SS_MODEL_OK);
    ss_selfcal_init(&app->selfcal, app->model_ok ? model : NULL, cfg->timing_bias_us,
                    cfg->timing_bias_frozen);
    ss_innovation_init(&app->innovation, app->model_ok ? model : NULL);
    app->state = app->model_ok ? SS_STATE_WAITING : SS_STATE_FAULT;
    app->init_status = (int)st;
    return app->model_ok;
}

bool ss_app_on_edge(ss_app_t *app, uint32_t t_us, bool closed)
{
    return ss_ring_push(&app->ring, t_us, closed);
}

static void send(ss_app_t *app, uint32_t id, const uint8_t data[8], uint8_t len)
{
    ss_can_frame_t f;
    memset(&f, 0, sizeof f);
    f.id = id;
    f.len = len;
    memcpy(f.data, data, len);
    if (app->cfg.send == NULL) {
        return; /* init refused the config: the node stays silent */
    }
    if (!app->cfg.send(app->cfg.send_ctx, &f)) {
        app->counters.tx_dropped++;
    }
}

static uint8_t next_counter(ss_app_t *app, unsigned which)
{
    const uint8_t c = app->tx_counter[which];
    app->tx_counter[which] = (uint8_t)((c + 1u) & COUNTER_MASK);
    return c;
}

static void send_checked(ss_app_t *app, uint32_t id, uint8_t data[8])
{
    data[7] = ss_frame_check_value(id, data); /* Crc is bits 56..63 of every checked frame */
    send(app, id, data, 8u);
}

/* The self-calibration's state; stride is the stride whose update it includes. Implausible: a
 * learned bias sum below the configured floor, which no contact switch has (its touchdown is seen
 * late, its liftoff early); a leg softer than the model's is learned this way. */
static void send_bias(ss_app_t *app, uint8_t stride)
{
    const ss_selfcal_t *c = &app->selfcal;
    const int32_t bias_us = ss_selfcal_bias_us(c); /* within +-SS_SELFCAL_MAX_BIAS_US */
    const int32_t floor_us = app->cfg.timing_bias_floor_us;
    const bool implausible = floor_us < 0 && c->n > 0u && bias_us < floor_us;
    uint8_t data[8];
    struct slipsense_timing_bias_t m = {
        .bias_sum = (int16_t)bias_us,
        .bias_std = ss_selfcal_std_us(c),
        .strides = (uint8_t)(c->n > 0xFFu ? 0xFFu : c->n),
        .stride = stride,
        .state = c->state,
        .implausible = implausible ? SLIPSENSE_TIMING_BIAS_IMPLAUSIBLE_BELOW_FLOOR_CHOICE
                                   : SLIPSENSE_TIMING_BIAS_IMPLAUSIBLE_PLAUSIBLE_CHOICE,
        .counter = next_counter(app, TX_BIAS),
        .crc = 0,
    };
    (void)slipsense_timing_bias_pack(data, &m, sizeof data);
    send_checked(app, SLIPSENSE_TIMING_BIAS_FRAME_ID, data);
}

/* ---- receive ---- */

static ss_rx_result_t reject(ss_app_t *app)
{
    app->counters.cmd_rejected++;
    return SS_RX_REJECTED;
}

static ss_rx_result_t rx_leg_command(ss_app_t *app, const ss_can_frame_t *frame)
{
    struct slipsense_leg_command_t m;
    if (frame->len != SLIPSENSE_LEG_COMMAND_LENGTH ||
        slipsense_leg_command_unpack(&m, frame->data, frame->len) != 0) {
        return reject(app);
    }
    if (m.crc != ss_frame_check_value(frame->id, frame->data)) {
        return reject(app);
    }
    if (m.boot_id != app->cfg.boot_id) {
        return reject(app); /* meant for another boot: recorded before a restart, or replayed */
    }
    if (app->have_counter) {
        const uint32_t advance = (uint32_t)(m.counter - app->last_counter) & COUNTER_MASK;
        if (advance == 0u) {
            return reject(app); /* repeated frame */
        }
        if (advance > COUNTER_MAX_ADVANCE) {
            /* Older, or more than 8 frames lost. Two checked frames in a row whose counters
             * follow each other mean the sender went on (or restarted) without us: take the
             * second one, as AUTOSAR E2E's resynchronisation does, so a long loss does not lock
             * out every good command after it. A single replayed old frame never passes. */
            const bool follows =
                app->have_outside && m.counter == ((app->outside_counter + 1u) & COUNTER_MASK);
            app->have_outside = true;
            app->outside_counter = m.counter;
            if (!follows) {
                return reject(app);
            }
        }
    }
    if (!slipsense_leg_command_phi_td_is_in_range(m.phi_td) ||
        !slipsense_leg_command_leg_length_td_is_in_range(m.leg_length_td) ||
        m.leg_length_td > app->cfg.leg_length_max_raw) {
        return reject(app);
    }
    app->have_counter = true;
    app->last_counter = m.counter;
    app->have_outside = false;
    app->active.phi_raw = m.phi_td;
    app->active.leg_length_raw = m.leg_length_td;
    app->have_cmd = true;
    app->cmd_fresh = true;
    app->counters.cmd_accepted++;
    return SS_RX_ACCEPTED;
}

/* Accepted with length 8, the check value, the node's own BootId, a counter other than the last
 * accepted one's (a repeated frame must not act twice: a second "set" after a "learn" would undo
 * it) and a known action; then acted on and answered with TIMING_BIAS. */
static ss_rx_result_t rx_bias_command(ss_app_t *app, const ss_can_frame_t *frame)
{
    struct slipsense_timing_bias_command_t m;
    if (frame->len != SLIPSENSE_TIMING_BIAS_COMMAND_LENGTH ||
        slipsense_timing_bias_command_unpack(&m, frame->data, frame->len) != 0 ||
        m.crc != ss_frame_check_value(frame->id, frame->data)) {
        return reject(app);
    }
    if (m.boot_id != app->cfg.boot_id) {
        return reject(app); /* meant for another boot: recorded before a restart, or replayed */
    }
    if ((app->have_bias_counter && m.counter == app->bias_counter) ||
        !slipsense_timing_bias_command_action_is_in_range(m.action)) {
        return reject(app);
    }
    app->have_bias_counter = true;
    app->bias_counter = m.counter;
    switch (m.action) {
    case SLIPSENSE_TIMING_BIAS_COMMAND_ACTION_LEARN_CHOICE: ss_selfcal_learn(&app->selfcal); break;
    case SLIPSENSE_TIMING_BIAS_COMMAND_ACTION_FREEZE_CHOICE:
        ss_selfcal_freeze(&app->selfcal);
        break;
    case SLIPSENSE_TIMING_BIAS_COMMAND_ACTION_RESET_CHOICE: ss_selfcal_reset(&app->selfcal); break;
    case SLIPSENSE_TIMING_BIAS_COMMAND_ACTION_SET_CHOICE:
        ss_selfcal_set(&app->selfcal, m.bias_sum);
        break;
    default: break; /* query: the answer below */
    }
    app->counters.bias_cmd_accepted++;
    send_bias(app, app->bias_stride);
    return SS_RX_ACCEPTED;
}

static bool in_dbc(uint32_t id)
{
    switch (id) {
    case SLIPSENSE_SIM_CONTACT_EDGE_FRAME_ID:
    case SLIPSENSE_SIM_CLOCK_FRAME_ID:
    case SLIPSENSE_LEG_COMMAND_FRAME_ID:
    case SLIPSENSE_TIMING_BIAS_COMMAND_FRAME_ID:
    case SLIPSENSE_APEX_ESTIMATE_FRAME_ID:
    case SLIPSENSE_APEX_PREDICTION_FRAME_ID:
    case SLIPSENSE_PHASE_TIMING_FRAME_ID:
    case SLIPSENSE_TIMING_BIAS_FRAME_ID:
    case SLIPSENSE_NODE_STATUS_FRAME_ID:
    case SLIPSENSE_NODE_COUNTERS_FRAME_ID:
    case SLIPSENSE_NODE_RX_FRAME_ID:
    case SLIPSENSE_NODE_IDENTITY_FRAME_ID:
    case SLIPSENSE_SIM_TRUTH_APEX_FRAME_ID: return true;
    default: return false;
    }
}

ss_rx_result_t ss_app_on_can_rx(ss_app_t *app, const ss_can_frame_t *frame)
{
    if (frame == NULL) {
        app->counters.rx_unknown++;
        return SS_RX_UNKNOWN;
    }
    if (frame->len > 8u) {
        if (frame->id == SLIPSENSE_LEG_COMMAND_FRAME_ID ||
            frame->id == SLIPSENSE_TIMING_BIAS_COMMAND_FRAME_ID) {
            return reject(app);
        }
        app->counters.rx_unknown++;
        return SS_RX_UNKNOWN;
    }
    if (frame->id == SLIPSENSE_LEG_COMMAND_FRAME_ID) {
        return rx_leg_command(app, frame);
    }
    if (frame->id == SLIPSENSE_TIMING_BIAS_COMMAND_FRAME_ID) {
        return rx_bias_command(app, frame);
    }
    if (in_dbc(frame->id)) {
        return SS_RX_IGNORED; /* the SIL port consumes SIM_* itself; the rest is others' output */
    }
    app->counters.rx_unknown++;
    return SS_RX_UNKNOWN;
}

/* ---- strides ---- */

static void latch_command(ss_app_t *app)
{
    app->td_cmd = app->active;
    app->td_cmd_status = !app->have_cmd   ? SS_STATUS_NO_CMD
                         : app->cmd_fresh ? 0u
                                          : SS_STATUS_STALE_CMD;
    app->cmd_fresh = false;
}

static int32_t duration_raw(uint32_t us)
{
    return us > (uint32_t)INT32_MAX ? INT32_MAX : (int32_t)us;
}

static uint8_t stride_status(uint8_t flags)
{
    uint8_t st = 0;
    st |= (flags & SS_STRIDE_DEBOUNCE) ? SS_STATUS_DEBOUNCE : 0u;
    st |= (flags & SS_STRIDE_MISSING) ? SS_STATUS_MISSING : 0u;
    st |= (flags & SS_STRIDE_STUCK) ? SS_STATUS_STUCK : 0u;
    return st;
}

static void send_estimate(ss_app_t *app, const ss_stride_t *s, const int32_t out[4], uint8_t status)
{
    uint8_t data[8];
    struct slipsense_apex_estimate_t est = {
        .xdot = (int16_t)out[0],
        .y = (uint16_t)out[1],
        .stride = (uint8_t)(s->index & 0xFFu),
        .status = status,
        .counter = next_counter(app, TX_ESTIMATE),
        .crc = 0,
    };
    (void)slipsense_apex_estimate_pack(data, &est, sizeof data);
    send_checked(app, SLIPSENSE_APEX_ESTIMATE_FRAME_ID, data);

    struct slipsense_apex_prediction_t pred = {
        .xdot_next = (int16_t)out[2],
        .y_next = (uint16_t)out[3],
        .stride = (uint8_t)(s->index & 0xFFu),
        .status = status,
        .counter = next_counter(app, TX_PREDICTION),
        .crc = 0,
    };
    (void)slipsense_apex_prediction_pack(data, &pred, sizeof data);
    send_checked(app, SLIPSENSE_APEX_PREDICTION_FRAME_ID, data);
}

static void send_timing(ss_app_t *app, const ss_stride_t *s)
{
    uint8_t data[8];
    struct slipsense_phase_timing_t m = {
        .t_flight = s->t_flight_us > PHASE_TIMING_MAX ? PHASE_TIMING_MAX : s->t_flight_us,
        .t_stance = s->t_stance_us > PHASE_TIMING_MAX ? PHASE_TIMING_MAX : s->t_stance_us,
        .stride = (uint8_t)(s->index & 0xFFu),
        .counter = next_counter(app, TX_TIMING),
        .flags = s->flags,
    };
    (void)slipsense_phase_timing_pack(data, &m, sizeof data);
    send(app, SLIPSENSE_PHASE_TIMING_FRAME_ID, data, SLIPSENSE_PHASE_TIMING_LENGTH);
}

/* Estimate from the stride and the command latched at its touchdown. A 7-input model also needs
 * stride i-1, the stride that ended at this one's starting liftoff; without it (first stride, or
 * a gap) no estimate is sent, only PHASE_TIMING, and the stride's status bits wait for the next
 * estimate so that none is lost. When stride i-1 is known and was estimated, its y_next and this
 * stride's y go through the model's two-window check, which flags the pair on the limit learned
 * so far (ss_innovation_flag) and, once the frames are out, learns from it (ss_innovation_learn,
 * taught by the switch-noise network where the model has one) unless either estimate lies
 * outside the trained region; a gap only skips the pair, the learned limit stays (the switch has not
 * changed). The timing-bias filter learns, after the estimate frames, only from a clean stride
 * whose commands (this one's and stride i-1's) were the controller's, not the boot default. */
static void on_stride(ss_app_t *app, const ss_stride_t *s)
{
    const uint32_t t_lo_before = s->t_td_us - s->t_flight_us;
    const bool history = app->prev_valid && app->prev_t_lo_us == t_lo_before;
    const uint8_t stride_st = stride_status(s->flags);
    if (app->model_ok && (app->model->n_inputs == 4u || history)) {
        const int32_t raw[SS_MLP_MAX_INPUTS] = {
            duration_raw(s->t_flight_us),
            duration_raw(s->t_stance_us),
            app->td_cmd.phi_raw,
            app->td_cmd.leg_length_raw,
            duration_raw(app->prev_t_stance_us),
            app->prev_cmd.phi_raw,
            app->prev_cmd.leg_length_raw,
        };
        const bool usable = stride_st == 0u &&
                            ((app->td_cmd_status | app->prev_cmd_status) & SS_STATUS_NO_CMD) == 0u;
        int32_t out[SS_MLP_N_OUTPUTS];
        uint8_t mlp_status = 0;
        (void)ss_selfcal_estimate(&app->selfcal, app->model, raw, out, &mlp_status);
        if (mlp_status & SS_MLP_STATUS_OUT_OF_REGION) {
            app->counters.out_of_region++;
        }
        app->counters.estimates++;
        const bool in_region = (mlp_status & SS_MLP_STATUS_OUT_OF_REGION) == 0u;
        const bool pair = history && app->prev_estimated;
        if (pair) {
            mlp_status |=
                ss_innovation_flag(&app->innovation, app->model, app->prev_y_next_raw, out[1]);
        }
        const uint8_t status =
            (uint8_t)(mlp_status | stride_st | app->pending_status | app->td_cmd_status);
        app->pending_status = 0;
        send_estimate(app, s, out, status);
        /* the estimate is out: the learning networks' time is not part of its latency */
        if (pair) {
            /* both windows without the timing bias the estimate was corrected by */
            int32_t prev_corr[SS_MLP_MAX_INPUTS], corr[SS_MLP_MAX_INPUTS];
            ss_selfcal_correct(&app->selfcal, SS_MLP_MAX_INPUTS, app->prev_raw, prev_corr);
            ss_selfcal_correct(&app->selfcal, SS_MLP_MAX_INPUTS, raw, corr);
            const int32_t noise_us = ss_innovation_pair_noise(app->model, prev_corr, corr);
            ss_innovation_learn(&app->innovation, app->model, app->prev_y_next_raw, out[1],
                                in_region && app->prev_in_region, noise_us);
        }
        app->prev_estimated = true;
        app->prev_in_region = in_region;
        app->prev_y_next_raw = out[3];
        for (unsigned k = 0; k < SS_MLP_MAX_INPUTS; k++) {
            app->prev_raw[k] = raw[k];
        }
        if (history) {
            (void)ss_selfcal_observe(&app->selfcal, app->model, raw, out, usable);
        }
        app->bias_stride = (uint8_t)(s->index & 0xFFu);
        send_bias(app, app->bias_stride);
    } else {
        app->pending_status |= stride_st;
        app->prev_estimated = false;
    }
    send_timing(app, s);
    app->prev_valid = true;
    app->prev_t_lo_us = s->t_lo_us;
    app->prev_t_stance_us = s->t_stance_us;
    app->prev_cmd = app->td_cmd;
    app->prev_cmd_status = app->td_cmd_status;
}

static void drain_edges(ss_app_t *app)
{
    const uint32_t ov = ss_ring_overflows(&app->ring);
    if (ov != app->ring_overflows_seen) {
        /* edges were dropped somewhere among those queued: start over rather than pair the
         * wrong ones */
        ss_contact_resync(&app->contact, ov - app->ring_overflows_seen);
        app->ring_overflows_seen = ov;
        app->prev_estimated = false; /* no two-window check across the lost edges */
    }
    ss_edge_t e;
    while (ss_ring_pop(&app->ring, &e)) {
        ss_stride_t s;
        switch (ss_contact_on_edge(&app->contact, e.t_us, e.closed != 0u, &s)) {
        case SS_CONTACT_TOUCHDOWN: latch_command(app); break;
        case SS_CONTACT_STRIDE: on_stride(app, &s); break;
        case SS_CONTACT_NONE:
        case SS_CONTACT_LIFTOFF: break;
        }
    }
}

/* ---- heartbeat ---- */

static uint8_t node_state(const ss_app_t *app)
{
    if (!app->model_ok || ss_contact_is_stuck(&app->contact)) {
        return SS_STATE_FAULT;
    }
    return app->contact.strides == 0u ? SS_STATE_WAITING : SS_STATE_RUNNING;
}

static void send_heartbeat(ss_app_t *app)
{
    uint8_t data[8];
    app->state = node_state(app);
    struct slipsense_node_status_t st = {
        .uptime = app->uptime_ms,
        .model_id = app->model_ok ? app->model->model_id : 0u,
        .boot_id = app->cfg.boot_id,
        .state = app->state,
        .counter = next_counter(app, TX_STATUS),
    };
    (void)slipsense_node_status_pack(data, &st, sizeof data);
    send(app, SLIPSENSE_NODE_STATUS_FRAME_ID, data, SLIPSENSE_NODE_STATUS_LENGTH);

    const ss_contact_t *c = &app->contact;
    struct slipsense_node_counters_t nc = {
        .cmd_rejected = (uint8_t)(app->counters.cmd_rejected & 0xFFu),
        .debounce_rejects = (uint8_t)(c->debounce_rejects & 0xFFu),
        .stuck_switch = (uint8_t)(c->stuck_events & 0xFFu),
        .missing_edges = (uint8_t)(c->missing_edges & 0xFFu),
        .out_of_region = (uint8_t)(app->counters.out_of_region & 0xFFu),
        .rx_unknown = (uint8_t)(app->counters.rx_unknown & 0xFFu),
        /* frames dropped up to now; this frame's own fate shows in the next one */
        .tx_dropped = (uint8_t)(app->counters.tx_dropped & 0xFFu),
        .counter = next_counter(app, TX_COUNTERS),
    };
    (void)slipsense_node_counters_pack(data, &nc, sizeof data);
    send(app, SLIPSENSE_NODE_COUNTERS_FRAME_ID, data, SLIPSENSE_NODE_COUNTERS_LENGTH);

    /* the two-window limit in force; a model without one (or a failed one) says 0 */
    const int32_t step_limit =
        app->model_ok ? ss_innovation_limit(&app->innovation, app->model) : 0;
    struct slipsense_node_rx_t rx = {
        .rx_lost = app->rx_lost,
        .step_limit = (uint16_t)(step_limit > 0xFFFF ? 0xFFFF : step_limit),
        .counter = next_counter(app, TX_RX),
    };
    (void)slipsense_node_rx_pack(data, &rx, sizeof data);
    send(app, SLIPSENSE_NODE_RX_FRAME_ID, data, SLIPSENSE_NODE_RX_LENGTH);

    struct slipsense_node_identity_t id = {
        .model_id = st.model_id,
        .robot_hash = app->cfg.robot_hash,
        .fw_major = SS_FW_VERSION_MAJOR,
        .fw_minor = SS_FW_VERSION_MINOR,
        .fw_patch = SS_FW_VERSION_PATCH,
        .counter = next_counter(app, TX_IDENTITY),
    };
    (void)slipsense_node_identity_pack(data, &id, sizeof data);
    send(app, SLIPSENSE_NODE_IDENTITY_FRAME_ID, data, SLIPSENSE_NODE_IDENTITY_LENGTH);
}

void ss_app_set_rx_lost(ss_app_t *app, uint32_t lost)
{
    app->rx_lost = lost;
}

static void advance_clock(ss_app_t *app, uint32_t now_us)
{
    if (!app->started) {
        app->started = true;
        app->last_now_us = now_us;
        app->next_heartbeat_us = now_us; /* announce at once */
        return;
    }
    const uint32_t dt = now_us - app->last_now_us;
    if (dt >= 0x80000000u) {
        return; /* the clock went back: keep the uptime monotonic */
    }
    app->last_now_us = now_us;
    app->uptime_rem_us += dt;
    app->uptime_ms += app->uptime_rem_us / 1000u;
    app->uptime_rem_us %= 1000u;
}

void ss_app_poll(ss_app_t *app, uint32_t now_us)
{
    if (app->cfg.send == NULL) {
        return; /* init refused the config */
    }
    advance_clock(app, now_us);
    drain_edges(app);
    ss_contact_poll(&app->contact, now_us);
    if (time_reached(now_us, app->next_heartbeat_us)) {
        send_heartbeat(app);
        app->next_heartbeat_us += app->cfg.heartbeat_period_us;
        if (time_reached(now_us, app->next_heartbeat_us)) {
            /* more than a period late: no burst of catch-up heartbeats */
            app->next_heartbeat_us = now_us + app->cfg.heartbeat_period_us;
        }
    }
}
