/* The checked node of fuzz_node.h. */
#include "fuzz_node.h"

#include <string.h>

#include "fuzz_util.h"
#include "model_default.h"

#define STATUS_DOCUMENTED 0xFFu /* APEX Status bits 1..128 (host/protocol/slipsense.dbc) */
#define FUZZ_BOOT_ID      0xA5u
#define FUZZ_ROBOT_HASH   0xC35Au

enum { TX_ESTIMATE, TX_PREDICTION, TX_TIMING, TX_STATUS, TX_COUNTERS, TX_BIAS, TX_RX, TX_IDENTITY };

static void check_alive(ss_fuzz_node_t *n, unsigned which, uint8_t counter)
{
    SS_FUZZ_CHECK(counter <= 15u, "counter %u", counter);
    if (n->have_counter[which]) {
        const uint8_t want = (uint8_t)((n->last_counter[which] + 1u) & 0x0Fu);
        SS_FUZZ_CHECK(counter == want, "frame %u: alive counter %u after %u", which, counter,
                      n->last_counter[which]);
    } else {
        SS_FUZZ_CHECK(counter == 0u, "frame %u: first alive counter %u", which, counter);
    }
    n->have_counter[which] = true;
    n->last_counter[which] = counter;
}

static void check_apex(ss_fuzz_node_t *n, const ss_can_frame_t *f)
{
    SS_FUZZ_CHECK(f->data[7] == ss_fuzz_check_value(f->id, f->data), "bad check value on 0x%x",
                  (unsigned)f->id);
    if (f->id == SLIPSENSE_APEX_ESTIMATE_FRAME_ID) {
        struct slipsense_apex_estimate_t m;
        SS_FUZZ_CHECK(slipsense_apex_estimate_unpack(&m, f->data, f->len) == 0, "unpack");
        SS_FUZZ_CHECK(!n->have_estimate && !n->expect_timing_stride, "estimate out of order");
        SS_FUZZ_CHECK((m.status & ~STATUS_DOCUMENTED) == 0u, "status 0x%x", m.status);
        if (!n->app.have_cmd) {
            SS_FUZZ_CHECK((m.status & (SS_STATUS_NO_CMD | SS_STATUS_STALE_CMD)) == SS_STATUS_NO_CMD,
                          "no command since boot but status 0x%x", m.status);
        }
        check_alive(n, TX_ESTIMATE, m.counter);
        n->estimate = m;
        n->have_estimate = true;
        return;
    }
    struct slipsense_apex_prediction_t m;
    SS_FUZZ_CHECK(slipsense_apex_prediction_unpack(&m, f->data, f->len) == 0, "unpack");
    SS_FUZZ_CHECK(n->have_estimate, "prediction without estimate");
    SS_FUZZ_CHECK(m.stride == n->estimate.stride && m.status == n->estimate.status,
                  "prediction stride/status %u/0x%x vs estimate %u/0x%x", m.stride, m.status,
                  n->estimate.stride, n->estimate.status);
    check_alive(n, TX_PREDICTION, m.counter);
    n->have_estimate = false;
    n->expect_bias = true;
    n->timing_stride = m.stride;
}

/* floor(sqrt(v)) by search: independent of the firmware's bitwise one. */
static uint32_t isqrt_ref(uint64_t v)
{
    uint64_t lo = 0, hi = 65536;
    while (lo + 1u < hi) {
        const uint64_t mid = (lo + hi) / 2u;
        if (mid * mid <= v) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    return (uint32_t)lo;
}

static void check_bias(ss_fuzz_node_t *n, const ss_can_frame_t *f)
{
    SS_FUZZ_CHECK(f->data[7] == ss_fuzz_check_value(f->id, f->data), "bad check value on 0x%x",
                  (unsigned)f->id);
    struct slipsense_timing_bias_t m;
    SS_FUZZ_CHECK(slipsense_timing_bias_unpack(&m, f->data, f->len) == 0, "unpack");
    const ss_selfcal_t *c = &n->app.selfcal;
    SS_FUZZ_CHECK(m.state == c->state && m.state <= SS_SELFCAL_FROZEN, "state %u", m.state);
    SS_FUZZ_CHECK(m.bias_sum >= -SS_SELFCAL_MAX_BIAS_US && m.bias_sum <= SS_SELFCAL_MAX_BIAS_US,
                  "bias %d", m.bias_sum);
    const int32_t applied = ss_selfcal_applied_q8(c);
    const int64_t frac = (int64_t)applied - 256 * (int64_t)m.bias_sum;
    SS_FUZZ_CHECK(frac >= -128 && frac < 128, "bias %d us for %d/256", m.bias_sum, (int)applied);
    SS_FUZZ_CHECK(c->n <= c->window, "n %u above the window %u", c->n, c->window);
    SS_FUZZ_CHECK(m.strides == (c->n > 255u ? 255u : c->n), "strides %u, n %u", m.strides, c->n);
    const int32_t floor_us = n->app.cfg.timing_bias_floor_us;
    const bool below = floor_us < 0 && c->n > 0u && m.bias_sum < floor_us;
    SS_FUZZ_CHECK(m.implausible == (below ? 1u : 0u), "implausible %u: bias %d, n %u, floor %d",
                  m.implausible, m.bias_sum, c->n, (int)floor_us);
    if (c->n == 0u) {
        SS_FUZZ_CHECK(m.bias_std == 0xFFFFu, "std %u with nothing averaged", m.bias_std);
    } else {
        const uint64_t noise = (uint64_t)c->noise_us;
        const uint32_t want = isqrt_ref(noise * noise / c->n);
        SS_FUZZ_CHECK(m.bias_std == (want > 0xFFFEu ? 0xFFFEu : want), "std %u, want %u",
                      m.bias_std, want);
    }
    if (n->in_rx) {
        SS_FUZZ_CHECK(n->rx_sent == 0u, "more than one answer to a command");
        SS_FUZZ_CHECK(m.stride == (n->have_bias_stride ? n->bias_stride : 0u),
                      "answer stride %u, last estimated %u", m.stride, n->bias_stride);
    } else {
        SS_FUZZ_CHECK(n->expect_bias, "TIMING_BIAS out of order");
        SS_FUZZ_CHECK(m.stride == n->timing_stride, "bias stride %u after estimate of %u", m.stride,
                      n->timing_stride);
        n->expect_bias = false;
        n->expect_timing_stride = true;
        n->have_bias_stride = true;
        n->bias_stride = m.stride;
    }
    check_alive(n, TX_BIAS, m.counter);
}

static void check_timing(ss_fuzz_node_t *n, const ss_can_frame_t *f)
{
    struct slipsense_phase_timing_t m;
    SS_FUZZ_CHECK(slipsense_phase_timing_unpack(&m, f->data, f->len) == 0, "unpack");
    SS_FUZZ_CHECK(!n->have_estimate, "estimate without prediction");
    SS_FUZZ_CHECK(!n->expect_bias, "estimate without TIMING_BIAS");
    if (n->expect_timing_stride) {
        SS_FUZZ_CHECK(m.stride == n->timing_stride, "timing stride %u after estimate of %u",
                      m.stride, n->timing_stride);
    }
    n->expect_timing_stride = false;
    check_alive(n, TX_TIMING, m.counter);
}

static void check_status(ss_fuzz_node_t *n, const ss_can_frame_t *f)
{
    struct slipsense_node_status_t m;
    SS_FUZZ_CHECK(slipsense_node_status_unpack(&m, f->data, f->len) == 0, "unpack");
    SS_FUZZ_CHECK(m.state <= SS_STATE_FAULT, "state %u", m.state);
    SS_FUZZ_CHECK(m.model_id == ss_model_default.model_id, "model id 0x%x", m.model_id);
    SS_FUZZ_CHECK(m.boot_id == FUZZ_BOOT_ID, "boot id %u", m.boot_id);
    if (n->have_uptime) {
        SS_FUZZ_CHECK((uint32_t)(m.uptime - n->last_uptime) < 0x80000000u,
                      "uptime went back %u -> %u", (unsigned)n->last_uptime, (unsigned)m.uptime);
    }
    n->have_uptime = true;
    n->last_uptime = m.uptime;
    SS_FUZZ_CHECK(++n->heartbeats_this_poll == 1u, "a burst of heartbeats in one poll");
    check_alive(n, TX_STATUS, m.counter);
}

static void check_counters(ss_fuzz_node_t *n, const ss_can_frame_t *f)
{
    struct slipsense_node_counters_t m;
    SS_FUZZ_CHECK(slipsense_node_counters_unpack(&m, f->data, f->len) == 0, "unpack");
    SS_FUZZ_CHECK(n->last_id == SLIPSENSE_NODE_STATUS_FRAME_ID, "counters not after status");
    SS_FUZZ_CHECK(m.cmd_rejected == (n->cmd_rejected & 0xFFu), "CmdRejected %u, tally %u",
                  m.cmd_rejected, (unsigned)n->cmd_rejected);
    SS_FUZZ_CHECK(m.rx_unknown == (n->rx_unknown & 0xFFu), "RxUnknown %u, tally %u", m.rx_unknown,
                  (unsigned)n->rx_unknown);
    SS_FUZZ_CHECK(m.tx_dropped == (n->n_refused & 0xFFu), "TxDropped %u, refused %u", m.tx_dropped,
                  (unsigned)n->n_refused);
    check_alive(n, TX_COUNTERS, m.counter);
}

static void check_rx(ss_fuzz_node_t *n, const ss_can_frame_t *f)
{
    struct slipsense_node_rx_t m;
    SS_FUZZ_CHECK(slipsense_node_rx_unpack(&m, f->data, f->len) == 0, "unpack");
    SS_FUZZ_CHECK(n->last_id == SLIPSENSE_NODE_COUNTERS_FRAME_ID, "rx not after counters");
    SS_FUZZ_CHECK(m.rx_lost == n->rx_lost, "RxLost %u, the port said %u", (unsigned)m.rx_lost,
                  (unsigned)n->rx_lost);
    /* the two-window limit in force stays between the model's floor and its card's limit (0
     * from a node whose model failed its check) */
    const ss_model_t *mdl = &ss_model_default;
    const int32_t hi = n->app.model_ok ? mdl->innovation_limit_raw : 0;
    const int32_t lo =
        (n->app.model_ok && mdl->innovation_floor_raw > 0) ? mdl->innovation_floor_raw : hi;
    SS_FUZZ_CHECK((int32_t)m.step_limit >= lo && (int32_t)m.step_limit <= hi,
                  "StepLimit %u outside [%d, %d]", (unsigned)m.step_limit, (int)lo, (int)hi);
    check_alive(n, TX_RX, m.counter);
}

static void check_identity(ss_fuzz_node_t *n, const ss_can_frame_t *f)
{
    struct slipsense_node_identity_t m;
    SS_FUZZ_CHECK(slipsense_node_identity_unpack(&m, f->data, f->len) == 0, "unpack");
    SS_FUZZ_CHECK(n->last_id == SLIPSENSE_NODE_RX_FRAME_ID, "identity not after rx");
    SS_FUZZ_CHECK(m.model_id == ss_model_default.model_id, "model id 0x%x", m.model_id);
    SS_FUZZ_CHECK(m.robot_hash == FUZZ_ROBOT_HASH, "robot hash 0x%x", m.robot_hash);
    SS_FUZZ_CHECK(m.fw_major == SS_FW_VERSION_MAJOR && m.fw_minor == SS_FW_VERSION_MINOR &&
                      m.fw_patch == SS_FW_VERSION_PATCH,
                  "firmware %u.%u.%u", m.fw_major, m.fw_minor, m.fw_patch);
    check_alive(n, TX_IDENTITY, m.counter);
}

static bool checked_send(void *ctx, const ss_can_frame_t *f)
{
    ss_fuzz_node_t *n = ctx;
    SS_FUZZ_CHECK(n->in_poll || (n->in_rx && f->id == SLIPSENSE_TIMING_BIAS_FRAME_ID),
                  "frame 0x%x sent outside ss_app_poll", (unsigned)f->id);
    SS_FUZZ_CHECK(f->len == 8u, "frame 0x%x of length %u", (unsigned)f->id, f->len);
    switch (f->id) {
    case SLIPSENSE_APEX_ESTIMATE_FRAME_ID:
    case SLIPSENSE_APEX_PREDICTION_FRAME_ID: check_apex(n, f); break;
    case SLIPSENSE_TIMING_BIAS_FRAME_ID: check_bias(n, f); break;
    case SLIPSENSE_PHASE_TIMING_FRAME_ID: check_timing(n, f); break;
    case SLIPSENSE_NODE_STATUS_FRAME_ID: check_status(n, f); break;
    case SLIPSENSE_NODE_COUNTERS_FRAME_ID: check_counters(n, f); break;
    case SLIPSENSE_NODE_RX_FRAME_ID: check_rx(n, f); break;
    case SLIPSENSE_NODE_IDENTITY_FRAME_ID: check_identity(n, f); break;
    default: SS_FUZZ_CHECK(false, "the node sent identifier 0x%x", (unsigned)f->id);
    }
    if (n->hook != NULL) {
        n->hook(n, f);
    }
    n->last_id = f->id;
    n->rx_sent += n->in_rx ? 1u : 0u;
    const bool refuse = ((n->refuse_mask >> (n->n_sent & 31u)) & 1u) != 0u;
    n->n_sent++;
    if (refuse) {
        n->n_refused++;
    }
    return !refuse;
}

void ss_fuzz_node_init(ss_fuzz_node_t *node, uint32_t cfg_bits, ss_fuzz_frame_hook hook,
                       void *hook_ctx)
{
    memset(node, 0, sizeof *node);
    node->hook = hook;
    node->hook_ctx = hook_ctx;
    ss_app_config_t cfg;
    ss_app_config_defaults(&cfg);
    cfg.send = checked_send;
    cfg.send_ctx = node;
    cfg.boot_id = FUZZ_BOOT_ID;
    cfg.robot_hash = FUZZ_ROBOT_HASH;
    /* small scales so that a few fuzz bytes cross every threshold */
    cfg.debounce_us = (cfg_bits & 0x0Fu) * 1000u;
    if (cfg_bits & 0x80u) { /* the longest stuck timeout; one more is refused */
        cfg.stuck_timeout_us = SS_APP_MAX_STUCK_TIMEOUT_US + 1u;
        SS_FUZZ_CHECK(!ss_app_init(&node->app, &ss_model_default, &cfg), "timeout 2^30 + 1 taken");
        cfg.stuck_timeout_us = SS_APP_MAX_STUCK_TIMEOUT_US;
    } else {
        cfg.stuck_timeout_us = (((cfg_bits >> 4) & 7u) + 1u) * 100000u;
    }
    cfg.heartbeat_period_us = (((cfg_bits >> 8) & 0x7Fu) + 1u) * 1000u;
    if (cfg_bits & 0x8000u) {
        cfg.leg_length_max_raw = 0xFFFFu;
    }
    /* the linked model's floor; one above 0 or below the bias range is refused */
    cfg.timing_bias_floor_us = 1;
    SS_FUZZ_CHECK(!ss_app_init(&node->app, &ss_model_default, &cfg), "floor 1 us taken");
    cfg.timing_bias_floor_us = -SS_SELFCAL_MAX_BIAS_US - 1;
    SS_FUZZ_CHECK(!ss_app_init(&node->app, &ss_model_default, &cfg), "floor -20001 us taken");
    cfg.timing_bias_floor_us = SS_MODEL_DEFAULT_BIAS_FLOOR_US;
    SS_FUZZ_CHECK(ss_app_init(&node->app, &ss_model_default, &cfg), "init %d",
                  node->app.init_status);
}

void ss_fuzz_node_poll(ss_fuzz_node_t *node, uint32_t now_us)
{
    node->in_poll = true;
    node->heartbeats_this_poll = 0;
    node->rx_lost = now_us * 2654435761u; /* any 32-bit value, changing from poll to poll */
    ss_app_set_rx_lost(&node->app, node->rx_lost);
    ss_app_poll(&node->app, now_us);
    node->in_poll = false;
    SS_FUZZ_CHECK(!node->have_estimate && !node->expect_bias && !node->expect_timing_stride,
                  "estimate frames left incomplete at the end of a poll");
    SS_FUZZ_CHECK(node->app.state <= SS_STATE_FAULT, "state %u", node->app.state);
}

ss_rx_result_t ss_fuzz_node_rx(ss_fuzz_node_t *node, const ss_can_frame_t *frame)
{
    node->in_rx = true;
    node->rx_sent = 0;
    const ss_rx_result_t r = ss_app_on_can_rx(&node->app, frame);
    node->in_rx = false;
    const bool answers =
        r == SS_RX_ACCEPTED && frame != NULL && frame->id == SLIPSENSE_TIMING_BIAS_COMMAND_FRAME_ID;
    SS_FUZZ_CHECK(node->rx_sent == (answers ? 1u : 0u), "%u frames sent for rx of 0x%x",
                  node->rx_sent, frame != NULL ? (unsigned)frame->id : 0u);
    switch (r) {
    case SS_RX_ACCEPTED:
    case SS_RX_IGNORED: break;
    case SS_RX_REJECTED: node->cmd_rejected++; break;
    case SS_RX_UNKNOWN: node->rx_unknown++; break;
    default: SS_FUZZ_CHECK(false, "rx result %d", (int)r);
    }
    return r;
}
