/* The node application: leg command checks, unknown frames, heartbeat, estimate frames at
 * liftoff (decoded with the generated unpack), TX drops, stuck switch, lost edges, the
 * timing-bias frames and commands. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>
#include <cmocka.h>

#include "model_default.h"
#include "slipsense.h"
#include "ss_app.h"
#include "ss_crc8.h"

#define MAX_FRAMES 512

typedef struct {
    ss_can_frame_t frames[MAX_FRAMES];
    uint32_t t_us[MAX_FRAMES]; /* the poll time at which each was sent */
    unsigned n;
    bool fail; /* simulate "no mailbox free" */
    uint32_t now;
} bus_t;

static bus_t bus;
static ss_app_t app;
/* The linked model with self-calibration off, whatever the linked model can do: the estimate is
 * then ss_mlp_infer of the raw durations. */
static ss_model_t model;

static bool fake_send(void *ctx, const ss_can_frame_t *f)
{
    bus_t *b = ctx;
    if (b->fail) {
        return false;
    }
    if (b->n < MAX_FRAMES) {
        b->t_us[b->n] = b->now;
        b->frames[b->n++] = *f;
    }
    return true;
}

static ss_app_config_t config(void)
{
    ss_app_config_t cfg;
    ss_app_config_defaults(&cfg);
    cfg.send = fake_send;
    cfg.send_ctx = &bus;
    cfg.boot_id = 42;
    cfg.leg_length_max_raw = 10000;
    return cfg;
}

static int setup(void **state)
{
    (void)state;
    memset(&bus, 0, sizeof bus);
    model = ss_model_default;
    model.selfcal_window = 0;
    const ss_app_config_t cfg = config();
    assert_true(ss_app_init(&app, &model, &cfg));
    return 0;
}

static void poll(uint32_t t)
{
    bus.now = t;
    ss_app_poll(&app, t);
}

static unsigned count_id(uint32_t id)
{
    unsigned n = 0;
    for (unsigned i = 0; i < bus.n; i++) {
        n += bus.frames[i].id == id;
    }
    return n;
}

static const ss_can_frame_t *last_id(uint32_t id)
{
    for (unsigned i = bus.n; i-- > 0;) {
        if (bus.frames[i].id == id) {
            return &bus.frames[i];
        }
    }
    return NULL;
}

/* Frames encoded by host.protocol.encode (Python, cantools + its CRC), independent of this code,
 * written by firmware/tests/make_test_frames.py. */
#include "test_frames.h"

static ss_can_frame_t frame(uint32_t id, const uint8_t *data, uint8_t len)
{
    ss_can_frame_t f;
    memset(&f, 0, sizeof f);
    f.id = id;
    f.len = len;
    memcpy(f.data, data, len > 8 ? 8 : len);
    return f;
}

/* A LEG_COMMAND built with the generated pack and the frame check value, for a given boot. */
static ss_can_frame_t leg_cmd_for_boot(uint16_t phi, uint16_t leg, uint8_t boot_id, uint8_t counter)
{
    struct slipsense_leg_command_t m = {.phi_td = phi,
                                        .leg_length_td = leg,
                                        .stride = 0,
                                        .boot_id = boot_id,
                                        .counter = counter,
                                        .crc = 0};
    uint8_t d[8];
    assert_int_equal(slipsense_leg_command_pack(d, &m, sizeof d), 8);
    d[7] = ss_frame_check_value(SLIPSENSE_LEG_COMMAND_FRAME_ID, d);
    return frame(SLIPSENSE_LEG_COMMAND_FRAME_ID, d, 8);
}

/* ... for the node under test's own boot. */
static ss_can_frame_t leg_cmd(uint16_t phi, uint16_t leg, uint8_t counter)
{
    return leg_cmd_for_boot(phi, leg, app.cfg.boot_id, counter);
}

static ss_rx_result_t rx(ss_can_frame_t f)
{
    return ss_app_on_can_rx(&app, &f);
}

/* ---- leg commands ---- */

static void test_python_encoded_commands_accepted(void **state)
{
    (void)state;
    assert_int_equal(rx(frame(0x100, k_cmd_py_1, 8)), SS_RX_ACCEPTED);
    assert_int_equal(app.active.phi_raw, 19000);
    assert_int_equal(app.active.leg_length_raw, 9500);
    assert_int_equal(rx(frame(0x100, k_cmd_py_2, 8)), SS_RX_ACCEPTED);
    assert_int_equal(app.active.phi_raw, 20000);
    assert_int_equal(app.active.leg_length_raw, 9000);
    assert_int_equal(app.counters.cmd_rejected, 0);
}

/* C packing plus the check value of one TIMING_BIAS: the bytes the Python encoder gave. */
static void assert_bias_packs_to(const struct slipsense_timing_bias_t *b, const uint8_t want[8])
{
    uint8_t d[8];
    assert_int_equal(slipsense_timing_bias_pack(d, b, sizeof d), 8);
    d[7] = ss_frame_check_value(SLIPSENSE_TIMING_BIAS_FRAME_ID, d);
    assert_memory_equal(d, want, 8);
}

static void test_c_packs_checked_frames_like_python(void **state)
{
    (void)state;
    /* the way ss_app sends a checked frame: generated pack with Crc 0, then the check value */
    struct slipsense_apex_estimate_t m = {
        .xdot = 1573, .y = 11983, .stride = 1, .status = 0, .counter = 0, .crc = 0};
    uint8_t d[8];
    assert_int_equal(slipsense_apex_estimate_pack(d, &m, sizeof d), 8);
    d[7] = ss_frame_check_value(SLIPSENSE_APEX_ESTIMATE_FRAME_ID, d);
    assert_memory_equal(d, k_est_py, 8);
    const ss_can_frame_t f = leg_cmd(19000, 9500, 1); /* Stride 0 */
    assert_memory_equal(f.data, k_cmd_py_0, 8);
    const struct slipsense_timing_bias_t implausible = {.bias_sum = -250,
                                                        .bias_std = 120,
                                                        .strides = 16,
                                                        .stride = 7,
                                                        .state = SS_SELFCAL_LEARNING,
                                                        .implausible = 1,
                                                        .counter = 5,
                                                        .crc = 0};
    assert_bias_packs_to(&implausible, k_bias_py);
    const struct slipsense_timing_bias_t plausible = {.bias_sum = 1400,
                                                      .bias_std = 100,
                                                      .strides = 255,
                                                      .stride = 200,
                                                      .state = SS_SELFCAL_FROZEN,
                                                      .implausible = 0,
                                                      .counter = 15,
                                                      .crc = 0};
    assert_bias_packs_to(&plausible, k_bias_plausible_py);
}

static void test_bad_crc_rejected(void **state)
{
    (void)state;
    uint8_t d[8];
    memcpy(d, k_cmd_py_1, 8);
    d[7] ^= 0x01;
    assert_int_equal(rx(frame(0x100, d, 8)), SS_RX_REJECTED);
    memcpy(d, k_cmd_py_1, 8);
    d[0] ^= 0x10; /* payload changed, Crc not */
    assert_int_equal(rx(frame(0x100, d, 8)), SS_RX_REJECTED);
    assert_int_equal(app.counters.cmd_rejected, 2);
    assert_false(app.have_cmd);
    assert_int_equal(app.active.phi_raw, 19000); /* still the default */
}

static void test_wrong_length_rejected(void **state)
{
    (void)state;
    assert_int_equal(rx(frame(0x100, k_cmd_py_1, 7)), SS_RX_REJECTED);
    assert_int_equal(rx(frame(0x100, k_cmd_py_1, 0)), SS_RX_REJECTED);
    ss_can_frame_t f = frame(0x100, k_cmd_py_1, 8);
    f.len = 200; /* never read past data[8] */
    assert_int_equal(rx(f), SS_RX_REJECTED);
    assert_int_equal(app.counters.cmd_rejected, 3);
    assert_false(app.have_cmd);
}

static void test_stale_counter_rejected(void **state)
{
    (void)state;
    assert_int_equal(rx(leg_cmd(19000, 9500, 5)), SS_RX_ACCEPTED);
    assert_int_equal(rx(leg_cmd(18000, 9500, 5)), SS_RX_REJECTED);  /* repeated */
    assert_int_equal(rx(leg_cmd(18000, 9500, 4)), SS_RX_REJECTED);  /* behind */
    assert_int_equal(rx(leg_cmd(18000, 9500, 14)), SS_RX_REJECTED); /* 9 ahead = 7 behind */
    assert_int_equal(app.active.phi_raw, 19000);
    assert_int_equal(rx(leg_cmd(18000, 9500, 7)), SS_RX_ACCEPTED);  /* one frame lost: fine */
    assert_int_equal(rx(leg_cmd(17000, 9500, 15)), SS_RX_ACCEPTED); /* 8 ahead */
    assert_int_equal(rx(leg_cmd(16000, 9500, 0)), SS_RX_ACCEPTED);  /* wraps modulo 16 */
    assert_int_equal(app.active.phi_raw, 16000);
    assert_int_equal(app.counters.cmd_rejected, 3);
}

static void test_counter_resyncs_after_a_long_loss(void **state)
{
    (void)state;
    assert_int_equal(rx(leg_cmd(19000, 9500, 1)), SS_RX_ACCEPTED);
    /* 9 commands lost: counter 11 is 10 ahead, outside the window */
    assert_int_equal(rx(leg_cmd(18000, 9500, 11)), SS_RX_REJECTED);
    assert_int_equal(app.active.phi_raw, 19000);
    /* the next one follows it: the sender went on without us, take it */
    assert_int_equal(rx(leg_cmd(17000, 9500, 12)), SS_RX_ACCEPTED);
    assert_int_equal(app.active.phi_raw, 17000);
    assert_int_equal(rx(leg_cmd(17500, 9500, 13)), SS_RX_ACCEPTED);
    /* one old frame replayed (3 behind), then a repeat of it: neither is taken */
    assert_int_equal(rx(leg_cmd(15000, 9500, 10)), SS_RX_REJECTED);
    assert_int_equal(rx(leg_cmd(15000, 9500, 10)), SS_RX_REJECTED);
    /* two old frames that do not follow each other: not taken either */
    assert_int_equal(rx(leg_cmd(15000, 9500, 7)), SS_RX_REJECTED);
    assert_int_equal(app.active.phi_raw, 17500);
    assert_int_equal(app.counters.cmd_rejected, 4);
    /* and the window still works from the resynchronised counter */
    assert_int_equal(rx(leg_cmd(16000, 9500, 14)), SS_RX_ACCEPTED);
    assert_int_equal(app.active.phi_raw, 16000);
}

static void test_commands_of_another_boot_never_steer(void **state)
{
    (void)state;
    assert_int_equal(app.cfg.boot_id, 42);
    assert_int_equal(rx(leg_cmd(19000, 9500, 1)), SS_RX_ACCEPTED);
    /* the right counter, a valid Crc, another boot: refused */
    assert_int_equal(rx(leg_cmd_for_boot(15000, 9500, 41, 2)), SS_RX_REJECTED);
    /* a whole recorded run of another boot, frames that follow each other beyond the window:
     * the resynchronisation rule never takes them */
    for (uint8_t c = 10; c < 16; c++) {
        assert_int_equal(rx(leg_cmd_for_boot(15000, 9500, 7, c)), SS_RX_REJECTED);
    }
    assert_int_equal(app.active.phi_raw, 19000);
    assert_int_equal(app.counters.cmd_rejected, 7);
    /* and they left the counter state alone: the next command of this boot is taken */
    assert_int_equal(rx(leg_cmd(18000, 9500, 2)), SS_RX_ACCEPTED);
    assert_int_equal(app.active.phi_raw, 18000);
}

static void test_out_of_range_rejected(void **state)
{
    (void)state;
    assert_int_equal(rx(leg_cmd(0, 9500, 1)), SS_RX_REJECTED);     /* phi = 0 */
    assert_int_equal(rx(leg_cmd(31416, 9500, 1)), SS_RX_REJECTED); /* phi = pi */
    assert_int_equal(rx(leg_cmd(65535, 9500, 1)), SS_RX_REJECTED);
    assert_int_equal(rx(leg_cmd(19000, 0, 1)), SS_RX_REJECTED);     /* length 0 */
    assert_int_equal(rx(leg_cmd(19000, 10001, 1)), SS_RX_REJECTED); /* longer than the leg */
    assert_int_equal(app.counters.cmd_rejected, 5);
    assert_false(app.have_cmd);
    assert_int_equal(rx(leg_cmd(31415, 10000, 1)), SS_RX_ACCEPTED); /* both at their limits */
    assert_int_equal(rx(leg_cmd(1, 1, 2)), SS_RX_ACCEPTED);
}

static void test_unknown_and_foreign_frames(void **state)
{
    (void)state;
    const uint8_t d[8] = {0};
    assert_int_equal(rx(frame(0x123, d, 8)), SS_RX_UNKNOWN);
    assert_int_equal(rx(frame(0x7FF, d, 0)), SS_RX_UNKNOWN);
    assert_int_equal(rx(frame(0x1FFFFFFF, d, 8)), SS_RX_UNKNOWN);
    ss_can_frame_t f = frame(0x555, d, 8);
    f.len = 255;
    assert_int_equal(rx(f), SS_RX_UNKNOWN);
    assert_int_equal(app.counters.rx_unknown, 4);
    /* in the DBC, but not the node's to consume: not errors */
    assert_int_equal(rx(frame(SLIPSENSE_SIM_TRUTH_APEX_FRAME_ID, d, 8)), SS_RX_IGNORED);
    assert_int_equal(rx(frame(SLIPSENSE_APEX_ESTIMATE_FRAME_ID, d, 3)), SS_RX_IGNORED);
    assert_int_equal(app.counters.rx_unknown, 4);
    assert_int_equal(app.counters.cmd_rejected, 0);
    poll(0); /* and they show on the bus */
    struct slipsense_node_counters_t nc;
    const ss_can_frame_t *c = last_id(SLIPSENSE_NODE_COUNTERS_FRAME_ID);
    assert_non_null(c);
    assert_int_equal(slipsense_node_counters_unpack(&nc, c->data, c->len), 0);
    assert_int_equal(nc.rx_unknown, 4);
}

/* ---- heartbeat ---- */

static void test_heartbeat_period(void **state)
{
    (void)state;
    const uint32_t t0 = 123456;
    for (uint32_t t = 0; t <= 1000000; t += 10000) {
        poll(t0 + t);
    }
    /* at t0, t0 + 100 ms, ..., t0 + 1 s */
    assert_int_equal(count_id(SLIPSENSE_NODE_STATUS_FRAME_ID), 11);
    assert_int_equal(count_id(SLIPSENSE_NODE_COUNTERS_FRAME_ID), 11);
    unsigned k = 0;
    for (unsigned i = 0; i < bus.n; i++) {
        if (bus.frames[i].id != SLIPSENSE_NODE_STATUS_FRAME_ID) {
            continue;
        }
        assert_int_equal(bus.t_us[i], t0 + 100000u * k);
        struct slipsense_node_status_t st;
        assert_int_equal(slipsense_node_status_unpack(&st, bus.frames[i].data, bus.frames[i].len),
                         0);
        assert_int_equal(st.uptime, 100u * k); /* ms since the first poll */
        assert_int_equal(st.model_id, ss_model_default.model_id);
        assert_int_equal(st.boot_id, 42);
        assert_int_equal(st.state, SS_STATE_WAITING);
        assert_int_equal(st.counter, k % 16u);
        k++;
    }
}

static void test_heartbeat_across_timer_wrap_and_late_poll(void **state)
{
    (void)state;
    poll(UINT32_MAX - 50000u);
    poll(49999u); /* 100 ms later, across the wrap */
    assert_int_equal(count_id(SLIPSENSE_NODE_STATUS_FRAME_ID), 2);
    poll(49999u + 350000u); /* 350 ms late: one heartbeat, not a burst */
    assert_int_equal(count_id(SLIPSENSE_NODE_STATUS_FRAME_ID), 3);
    poll(49999u + 400000u);
    assert_int_equal(count_id(SLIPSENSE_NODE_STATUS_FRAME_ID), 3);
    poll(49999u + 450000u);
    assert_int_equal(count_id(SLIPSENSE_NODE_STATUS_FRAME_ID), 4);
    struct slipsense_node_status_t st;
    const ss_can_frame_t *f = last_id(SLIPSENSE_NODE_STATUS_FRAME_ID);
    slipsense_node_status_unpack(&st, f->data, f->len);
    assert_int_equal(st.uptime, 550); /* ms */
}

/* ---- strides ---- */

static void check_crc(const ss_can_frame_t *f)
{
    assert_int_equal(f->len, 8);
    assert_int_equal(f->data[7], ss_frame_check_value(f->id, f->data));
}

static void run_stride(uint32_t td, uint32_t lo)
{
    assert_true(ss_app_on_edge(&app, td, true));
    poll(td);
    assert_true(ss_app_on_edge(&app, lo, false));
    poll(lo);
}

static void test_estimate_frames_at_liftoff(void **state)
{
    (void)state;
    assert_true(ss_app_on_edge(&app, 1000, false));
    poll(1000);
    rx(leg_cmd(19000, 9500, 1));
    /* stride 0: no history yet for the 7-input model; T_s 180000 us lies inside the trained region */
    run_stride(401000, 581000);
    assert_int_equal(count_id(SLIPSENSE_APEX_ESTIMATE_FRAME_ID), 0);
    assert_int_equal(count_id(SLIPSENSE_PHASE_TIMING_FRAME_ID), 1);
    const ss_can_frame_t *f = last_id(SLIPSENSE_PHASE_TIMING_FRAME_ID);
    struct slipsense_phase_timing_t pt;
    assert_int_equal(slipsense_phase_timing_unpack(&pt, f->data, f->len), 0);
    assert_int_equal(pt.t_flight, 400000);
    assert_int_equal(pt.t_stance, 180000);
    assert_int_equal(pt.stride, 0);
    assert_int_equal(pt.flags, 0);

    rx(leg_cmd(18000, 9000, 2));
    run_stride(1001000, 1151000); /* stride 1: T_f 420000, T_s 150000 */
    assert_int_equal(count_id(SLIPSENSE_APEX_ESTIMATE_FRAME_ID), 1);
    unsigned before = 0;
    while (bus.frames[before].id != SLIPSENSE_APEX_ESTIMATE_FRAME_ID) {
        before++;
    }
    /* order: estimate, prediction, timing bias, timing */
    assert_int_equal(bus.frames[before].id, SLIPSENSE_APEX_ESTIMATE_FRAME_ID);
    assert_int_equal(bus.frames[before + 1].id, SLIPSENSE_APEX_PREDICTION_FRAME_ID);
    assert_int_equal(bus.frames[before + 2].id, SLIPSENSE_TIMING_BIAS_FRAME_ID);
    assert_int_equal(bus.frames[before + 3].id, SLIPSENSE_PHASE_TIMING_FRAME_ID);
    assert_int_equal(bus.t_us[before], 1151000); /* sent in the poll that saw the liftoff */

    const int32_t raw[7] = {420000, 150000, 18000, 9000, 180000, 19000, 9500};
    int32_t out[4];
    uint8_t mst;
    ss_mlp_infer(&model, raw, out, &mst);
    /* inside the trained region; whatever the consistency check says travels unchanged */
    assert_int_equal(mst & (uint8_t)~SS_MLP_STATUS_INCONSISTENT, 0);

    struct slipsense_apex_estimate_t est;
    f = &bus.frames[before];
    check_crc(f);
    assert_int_equal(slipsense_apex_estimate_unpack(&est, f->data, f->len), 0);
    assert_int_equal(est.xdot, out[0]);
    assert_int_equal(est.y, out[1]);
    assert_int_equal(est.stride, 1);
    assert_int_equal(est.status, mst);
    assert_int_equal(est.counter, 0);
    struct slipsense_apex_prediction_t pred;
    f = &bus.frames[before + 1];
    check_crc(f);
    assert_int_equal(slipsense_apex_prediction_unpack(&pred, f->data, f->len), 0);
    assert_int_equal(pred.xdot_next, out[2]);
    assert_int_equal(pred.y_next, out[3]);
    assert_int_equal(pred.stride, 1);
    assert_int_equal(pred.status, mst);

    /* stride 2 without a new command: the last one is used and flagged */
    run_stride(1551000, 1751000);
    f = last_id(SLIPSENSE_APEX_ESTIMATE_FRAME_ID);
    assert_int_equal(slipsense_apex_estimate_unpack(&est, f->data, f->len), 0);
    assert_int_equal(est.status & SS_STATUS_STALE_CMD, SS_STATUS_STALE_CMD);
    assert_int_equal(est.stride, 2);
    assert_int_equal(est.counter, 1);
    const int32_t raw2[7] = {400000, 200000, 18000, 9000, 150000, 18000, 9000};
    ss_mlp_infer(&model, raw2, out, &mst);
    assert_int_equal(est.xdot, out[0]);
    assert_int_equal(est.y, out[1]);
}

static void test_no_command_since_boot_flagged(void **state)
{
    (void)state;
    ss_app_on_edge(&app, 1000, false);
    poll(1000);
    run_stride(401000, 601000);
    run_stride(1001000, 1201000);
    const ss_can_frame_t *f = last_id(SLIPSENSE_APEX_ESTIMATE_FRAME_ID);
    assert_non_null(f);
    struct slipsense_apex_estimate_t est;
    slipsense_apex_estimate_unpack(&est, f->data, f->len);
    assert_int_equal(est.status & (SS_STATUS_NO_CMD | SS_STATUS_STALE_CMD), SS_STATUS_NO_CMD);
}

static void test_debounce_flag_reaches_estimate_and_counters(void **state)
{
    (void)state;
    ss_app_on_edge(&app, 1000, false);
    run_stride(401000, 601000);
    ss_app_on_edge(&app, 1001000, true);
    ss_app_on_edge(&app, 1001200, false); /* bounce */
    ss_app_on_edge(&app, 1001400, true);
    ss_app_on_edge(&app, 1201000, false);
    poll(1201000);
    const ss_can_frame_t *f = last_id(SLIPSENSE_APEX_ESTIMATE_FRAME_ID);
    assert_non_null(f);
    struct slipsense_apex_estimate_t est;
    slipsense_apex_estimate_unpack(&est, f->data, f->len);
    assert_int_equal(est.status & SS_STATUS_DEBOUNCE, SS_STATUS_DEBOUNCE);
    struct slipsense_phase_timing_t pt;
    f = last_id(SLIPSENSE_PHASE_TIMING_FRAME_ID);
    slipsense_phase_timing_unpack(&pt, f->data, f->len);
    assert_int_equal(pt.flags, SS_STRIDE_DEBOUNCE);
    assert_int_equal(pt.t_stance, 200000);
    poll(1201000 + 100000); /* next heartbeat */
    struct slipsense_node_counters_t nc;
    f = last_id(SLIPSENSE_NODE_COUNTERS_FRAME_ID);
    slipsense_node_counters_unpack(&nc, f->data, f->len);
    assert_int_equal(nc.debounce_rejects, 1);
}

static void test_stuck_switch_fault_state(void **state)
{
    (void)state;
    ss_app_on_edge(&app, 1000, false);
    run_stride(401000, 601000);
    for (uint32_t t = 700000; t <= 3000000; t += 100000) {
        poll(t); /* no edge for more than 2 s */
    }
    struct slipsense_node_status_t st;
    const ss_can_frame_t *f = last_id(SLIPSENSE_NODE_STATUS_FRAME_ID);
    slipsense_node_status_unpack(&st, f->data, f->len);
    assert_int_equal(st.state, SS_STATE_FAULT);
    struct slipsense_node_counters_t nc;
    f = last_id(SLIPSENSE_NODE_COUNTERS_FRAME_ID);
    slipsense_node_counters_unpack(&nc, f->data, f->len);
    assert_int_equal(nc.stuck_switch, 1);
    /* the switch works again: two strides later the estimate carries the stuck bit */
    run_stride(3100000, 3300000);
    run_stride(3700000, 3900000);
    run_stride(4300000, 4500000);
    f = last_id(SLIPSENSE_PHASE_TIMING_FRAME_ID);
    struct slipsense_phase_timing_t pt;
    slipsense_phase_timing_unpack(&pt, f->data, f->len);
    assert_int_equal(pt.t_flight, 400000);
    assert_int_equal(count_id(SLIPSENSE_APEX_ESTIMATE_FRAME_ID), 1); /* the stride with history */
    struct slipsense_apex_estimate_t est;
    f = last_id(SLIPSENSE_APEX_ESTIMATE_FRAME_ID);
    slipsense_apex_estimate_unpack(&est, f->data, f->len);
    assert_int_equal(est.status & SS_STATUS_STUCK, SS_STATUS_STUCK); /* not lost on the way */
    poll(4600000);
    f = last_id(SLIPSENSE_NODE_STATUS_FRAME_ID);
    slipsense_node_status_unpack(&st, f->data, f->len);
    assert_int_equal(st.state, SS_STATE_RUNNING);
}

static void test_rx_lost_goes_out_with_every_heartbeat(void **state)
{
    (void)state;
    poll(1000); /* boot: 0 lost */
    ss_app_set_rx_lost(&app, 7u);
    poll(1000 + 100000);
    ss_app_set_rx_lost(&app, 0xFFFFFFFFu); /* a running total: it wraps, the frame carries it */
    poll(1000 + 200000);
    assert_int_equal(count_id(SLIPSENSE_NODE_RX_FRAME_ID), 3);
    const uint32_t want[3] = {0u, 7u, 0xFFFFFFFFu};
    unsigned k = 0;
    for (unsigned i = 0; i < bus.n; i++) {
        if (bus.frames[i].id != SLIPSENSE_NODE_RX_FRAME_ID) {
            continue;
        }
        assert_true(i > 0 && bus.frames[i - 1].id == SLIPSENSE_NODE_COUNTERS_FRAME_ID);
        struct slipsense_node_rx_t m;
        assert_int_equal(slipsense_node_rx_unpack(&m, bus.frames[i].data, bus.frames[i].len), 0);
        assert_int_equal(m.rx_lost, want[k]);
        /* no stride yet: the limit the card set for its switch */
        assert_int_equal(m.step_limit, ss_model_default.innovation_limit_raw);
        assert_int_equal(m.counter, k); /* its own alive counter */
        k++;
    }
}

static void test_identity_goes_out_with_every_heartbeat(void **state)
{
    (void)state;
    ss_app_config_t cfg = config();
    assert_int_equal(cfg.robot_hash, 0); /* the default: unknown */
    cfg.robot_hash = 0xBEEFu;
    assert_true(ss_app_init(&app, &model, &cfg));
    for (uint32_t k = 0; k < 18u; k++) { /* past a wrap of the alive counter */
        poll(1000u + 100000u * k);
    }
    assert_int_equal(count_id(SLIPSENSE_NODE_IDENTITY_FRAME_ID), 18);
    unsigned k = 0;
    for (unsigned i = 0; i < bus.n; i++) {
        if (bus.frames[i].id != SLIPSENSE_NODE_IDENTITY_FRAME_ID) {
            continue;
        }
        assert_true(i > 0 && bus.frames[i - 1].id == SLIPSENSE_NODE_RX_FRAME_ID);
        assert_int_equal(bus.frames[i].len, SLIPSENSE_NODE_IDENTITY_LENGTH);
        struct slipsense_node_identity_t m;
        assert_int_equal(slipsense_node_identity_unpack(&m, bus.frames[i].data, bus.frames[i].len),
                         0);
        assert_int_equal(m.model_id, ss_model_default.model_id);
        assert_int_equal(m.robot_hash, 0xBEEFu);
        assert_int_equal(m.fw_major, SS_FW_VERSION_MAJOR);
        assert_int_equal(m.fw_minor, SS_FW_VERSION_MINOR);
        assert_int_equal(m.fw_patch, SS_FW_VERSION_PATCH);
        assert_int_equal(m.counter, k % 16u); /* its own alive counter */
        k++;
    }
}

static void test_identity_of_a_rejected_model(void **state)
{
    (void)state;
    ss_model_t bad = model;
    bad.n_inputs = 5;
    const ss_app_config_t cfg = config();
    assert_false(ss_app_init(&app, &bad, &cfg));
    poll(1000);
    const ss_can_frame_t *f = last_id(SLIPSENSE_NODE_IDENTITY_FRAME_ID);
    assert_non_null(f);
    struct slipsense_node_identity_t m;
    assert_int_equal(slipsense_node_identity_unpack(&m, f->data, f->len), 0);
    assert_int_equal(m.model_id, 0); /* as NODE_STATUS.ModelId */
    assert_int_equal(m.robot_hash, 0);
    assert_int_equal(m.fw_major, SS_FW_VERSION_MAJOR);
}

static void test_tx_dropped_counted(void **state)
{
    (void)state;
    ss_app_config_t cfg = config();
    cfg.heartbeat_period_us = 10000000; /* no heartbeat inside the window of failures */
    cfg.stuck_timeout_us = 20000000;
    ss_app_init(&app, &model, &cfg);
    ss_app_on_edge(&app, 1000, false);
    run_stride(401000, 601000);
    bus.fail = true;
    run_stride(1001000, 1201000); /* estimate, prediction, timing bias, timing: 4 drops */
    assert_int_equal(app.counters.tx_dropped, 4);
    bus.fail = false;
    poll(401000 + 10000000);
    struct slipsense_node_counters_t nc;
    const ss_can_frame_t *f = last_id(SLIPSENSE_NODE_COUNTERS_FRAME_ID);
    slipsense_node_counters_unpack(&nc, f->data, f->len);
    assert_int_equal(nc.tx_dropped, 4);
    /* the counters still advanced: the receiver sees the gap */
    run_stride(1601000, 1801000);
    struct slipsense_apex_estimate_t est;
    f = last_id(SLIPSENSE_APEX_ESTIMATE_FRAME_ID);
    slipsense_apex_estimate_unpack(&est, f->data, f->len);
    assert_int_equal(est.counter, 1);
}

static void test_ring_overflow_resyncs(void **state)
{
    (void)state;
    uint32_t t = 1000;
    for (unsigned i = 0; i < SS_RING_SIZE + 6u; i++) { /* the main loop stalls */
        ss_app_on_edge(&app, t, (i % 2u) == 1u);
        t += 200000;
    }
    poll(t);
    struct slipsense_node_counters_t nc;
    const ss_can_frame_t *f = last_id(SLIPSENSE_NODE_COUNTERS_FRAME_ID);
    slipsense_node_counters_unpack(&nc, f->data, f->len);
    assert_int_equal(nc.missing_edges, 6);
    /* the queued edges were replayed from an unknown phase; the first stride is flagged */
    unsigned i = 0;
    while (i < bus.n && bus.frames[i].id != SLIPSENSE_PHASE_TIMING_FRAME_ID) {
        i++;
    }
    assert_true(i < bus.n);
    struct slipsense_phase_timing_t pt;
    slipsense_phase_timing_unpack(&pt, bus.frames[i].data, bus.frames[i].len);
    assert_int_equal(pt.flags, SS_STRIDE_MISSING);
    assert_int_equal(pt.t_flight, 200000);
}

static void test_missing_edge_gap_gets_no_false_history(void **state)
{
    (void)state;
    ss_app_on_edge(&app, 1000, false);
    run_stride(401000, 601000);
    run_stride(1001000, 1201000); /* estimated, with stride 0 as history */
    assert_int_equal(count_id(SLIPSENSE_APEX_ESTIMATE_FRAME_ID), 1);
    /* the touchdown at 1601000 is lost: the liftoff at 1801000 repeats the open state */
    ss_app_on_edge(&app, 1801000, false);
    poll(1801000);
    run_stride(2201000, 2401000); /* its stride i-1 is unknown: timing only */
    assert_int_equal(count_id(SLIPSENSE_APEX_ESTIMATE_FRAME_ID), 1);
    assert_int_equal(count_id(SLIPSENSE_PHASE_TIMING_FRAME_ID), 3);
    run_stride(2801000, 3001000);
    assert_int_equal(count_id(SLIPSENSE_APEX_ESTIMATE_FRAME_ID), 2);
    struct slipsense_apex_estimate_t est;
    const ss_can_frame_t *f = last_id(SLIPSENSE_APEX_ESTIMATE_FRAME_ID);
    slipsense_apex_estimate_unpack(&est, f->data, f->len);
    assert_int_equal(est.status & SS_STATUS_MISSING, SS_STATUS_MISSING);
}

static void test_bad_model_runs_in_fault(void **state)
{
    (void)state;
    ss_model_t bad = model;
    bad.n_inputs = 5;
    const ss_app_config_t cfg = config();
    assert_false(ss_app_init(&app, &bad, &cfg));
    assert_int_equal(app.init_status, SS_MODEL_ERR_N_INPUTS);
    ss_app_on_edge(&app, 1000, false);
    run_stride(401000, 601000);
    run_stride(1001000, 1201000);
    assert_int_equal(count_id(SLIPSENSE_APEX_ESTIMATE_FRAME_ID), 0);
    struct slipsense_node_status_t st;
    const ss_can_frame_t *f = last_id(SLIPSENSE_NODE_STATUS_FRAME_ID);
    slipsense_node_status_unpack(&st, f->data, f->len);
    assert_int_equal(st.state, SS_STATE_FAULT);
}

static void test_bad_config_refused(void **state)
{
    (void)state;
    ss_app_config_t cfg = config();
    cfg.send = NULL;
    assert_false(ss_app_init(&app, &model, &cfg));
    assert_int_equal(app.init_status, SS_APP_ERR_CONFIG);
    ss_app_poll(&app, 0); /* harmless */
    cfg = config();
    cfg.heartbeat_period_us = 0;
    assert_false(ss_app_init(&app, &model, &cfg));
    cfg = config();
    cfg.stuck_timeout_us = 0x80000000u;
    assert_false(ss_app_init(&app, &model, &cfg));
    assert_int_equal(bus.n, 0);
}

/* ---- two-window check ---- */

/* A hand-made network, one layer, whose outputs the stride's durations set exactly (raw units):
 * y = 10000 + (T_f - 400000) / 2 and y_next = 10000 + (T_s - 200000) / 2, xdot and xdot_next
 * 0. The layer takes 8 inputs, so the same weights serve a 4-input and a 7-input model. */
static _Alignas(4) int16_t innov_w[4 * 8];
static const int32_t innov_b[4] = {0, 0, 0, 0};
static ss_dense_t innov_layer;
static ss_model_t innov_model;

static void innov_model_init(uint8_t n_inputs, int32_t limit)
{
    memset(innov_w, 0, sizeof innov_w);
    innov_w[1 * 8 + 0] = 1; /* y <- T_f */
    innov_w[3 * 8 + 1] = 1; /* y_next <- T_s */
    /* mult 2, shift 1: (2 acc + 1) >> 1 = acc, a copy */
    innov_layer = (ss_dense_t){8, 4, innov_w, innov_b, 2, 1, 0};
    memset(&innov_model, 0, sizeof innov_model);
    innov_model.model_id = 0x1234u;
    innov_model.n_inputs = n_inputs;
    innov_model.n_layers = 1;
    innov_model.layers = &innov_layer;
    static const int32_t offset[7] = {400000, 200000, 19000, 10000, 200000, 19000, 10000};
    for (unsigned k = 0; k < 7u; k++) {
        innov_model.in_offset[k] = offset[k];
        innov_model.in_mult[k] = 1; /* shift 1: (raw - offset) / 2, exact for even differences */
        innov_model.in_shift[k] = 1;
        innov_model.in_min[k] = INT32_MIN;
        innov_model.in_max[k] = INT32_MAX;
    }
    for (unsigned k = 0; k < 4u; k++) {
        innov_model.out_mult[k] = 2;
        innov_model.out_shift[k] = 1;
        innov_model.out_offset[k] = (k % 2u == 1u) ? 10000 : 0;
    }
    innov_model.innovation_limit_raw = limit;
    const ss_app_config_t cfg = config();
    assert_true(ss_app_init(&app, &innov_model, &cfg));
    assert_false(app.prev_estimated);
}

static uint32_t innov_t; /* the last liftoff */

static void innov_start(void)
{
    innov_t = 1000;
    assert_true(ss_app_on_edge(&app, innov_t, false));
    poll(innov_t);
}

/* One stride after the last liftoff: flight t_f, stance t_s. */
static void innov_stride(uint32_t t_f, uint32_t t_s)
{
    run_stride(innov_t + t_f, innov_t + t_f + t_s);
    innov_t += t_f + t_s;
}

/* A lost touchdown: the liftoff repeats the open state 600 ms after the last one, so the next
 * stride does not follow the last one. */
static void innov_gap(void)
{
    innov_t += 600000u;
    assert_true(ss_app_on_edge(&app, innov_t, false));
    poll(innov_t);
}

/* NODE_RX.StepLimit of a heartbeat sent 150 ms after the last liftoff, before the next edge. */
static uint16_t innov_step_limit_on_bus(void)
{
    poll(innov_t + 150000u);
    const ss_can_frame_t *f = last_id(SLIPSENSE_NODE_RX_FRAME_ID);
    assert_non_null(f);
    struct slipsense_node_rx_t m;
    assert_int_equal(slipsense_node_rx_unpack(&m, f->data, f->len), 0);
    return m.step_limit;
}

/* The last estimate: its y and y_next (checked against want), and whether it is flagged. */
static bool innov_flagged(uint16_t want_y, uint16_t want_y_next)
{
    struct slipsense_apex_estimate_t est;
    struct slipsense_apex_prediction_t pred;
    const ss_can_frame_t *f = last_id(SLIPSENSE_APEX_ESTIMATE_FRAME_ID);
    assert_non_null(f);
    assert_int_equal(slipsense_apex_estimate_unpack(&est, f->data, f->len), 0);
    f = last_id(SLIPSENSE_APEX_PREDICTION_FRAME_ID);
    assert_non_null(f);
    assert_int_equal(slipsense_apex_prediction_unpack(&pred, f->data, f->len), 0);
    assert_int_equal(est.y, want_y);
    assert_int_equal(pred.y_next, want_y_next);
    assert_int_equal(est.stride, pred.stride);
    assert_int_equal(est.status, pred.status); /* the same status in both frames */
    /* the hand-made network alone never sets the bit: only the two-window check does */
    return (est.status & SS_MLP_STATUS_INCONSISTENT) != 0;
}

static void test_innovation_flags_a_jump_from_the_prediction(void **state)
{
    (void)state;
    innov_model_init(4, 50);
    assert_int_equal(ss_model_check(&innov_model), SS_MODEL_OK);
    innov_start();
    innov_stride(400000, 200000); /* stride 0: nothing before it */
    assert_false(innov_flagged(10000, 10000));
    innov_stride(400100, 200000); /* y 10050: 50 above the prediction 10000, at the limit */
    assert_false(innov_flagged(10050, 10000));
    innov_stride(400000, 200204); /* y 10000 as predicted; predicts 10102 */
    assert_false(innov_flagged(10000, 10102));
    innov_stride(400000, 200000); /* y 10000: 102 below the prediction */
    assert_true(innov_flagged(10000, 10000));
    innov_stride(400102, 200000); /* y 10051: 51 above */
    assert_true(innov_flagged(10051, 10000));
    assert_int_equal(count_id(SLIPSENSE_APEX_ESTIMATE_FRAME_ID), 5);

    /* a gap: the stride after it is estimated (4 inputs need no history) but not compared */
    innov_gap();
    innov_stride(401000, 200000); /* y 10500: 500 above the last prediction */
    assert_int_equal(count_id(SLIPSENSE_APEX_ESTIMATE_FRAME_ID), 6);
    assert_false(innov_flagged(10500, 10000));
    innov_stride(400000, 200400); /* consecutive again: compared, y as predicted */
    assert_false(innov_flagged(10000, 10200));
    innov_stride(400000, 200000); /* 200 below */
    assert_true(innov_flagged(10000, 10000));
}

static void test_innovation_off_or_within_the_limit(void **state)
{
    (void)state;
    /* limit 0: no check, whatever the jump */
    innov_model_init(4, 0);
    innov_start();
    innov_stride(400000, 200000);
    assert_false(innov_flagged(10000, 10000));
    innov_stride(420000, 200000); /* y 20000: 10000 above */
    assert_false(innov_flagged(20000, 10000));
    innov_stride(400000, 260000); /* 10000 below, predicts 40000 */
    assert_false(innov_flagged(10000, 40000));
    innov_stride(400000, 200000); /* 30000 below */
    assert_false(innov_flagged(10000, 10000));

    /* a large limit: the same strides stay inside it */
    memset(&bus, 0, sizeof bus);
    innov_model_init(4, 30000);
    innov_start();
    innov_stride(400000, 200000);
    innov_stride(420000, 200000);
    assert_false(innov_flagged(20000, 10000));
    innov_stride(400000, 260000);
    assert_false(innov_flagged(10000, 40000));
    innov_stride(400000, 200000);
    assert_false(innov_flagged(10000, 10000)); /* 30000 below: at the limit */
    innov_stride(400000, 200000);
    assert_false(innov_flagged(10000, 10000));

    /* a negative limit is refused: the node runs in FAULT */
    memset(&bus, 0, sizeof bus);
    innov_model_init(4, 0);
    innov_model.innovation_limit_raw = -1;
    const ss_app_config_t cfg = config();
    assert_false(ss_app_init(&app, &innov_model, &cfg));
    assert_int_equal(app.init_status, SS_MODEL_ERR_INNOVATION);
}

/* The same hand-made network, learning its limit: limit, floor 20, gain 4.0, rate 1/4. */
static void innov_model_learning(int32_t limit)
{
    innov_model_init(4, limit);
    innov_model.innovation_floor_raw = 20;
    innov_model.innovation_gain_q8 = 1024;
    innov_model.innovation_rate_shift = 2;
    assert_int_equal(ss_model_check(&innov_model), SS_MODEL_OK);
    const ss_app_config_t cfg = config();
    assert_true(ss_app_init(&app, &innov_model, &cfg));
}

static void test_innovation_learned_limit_tightens_on_a_clean_switch(void **state)
{
    (void)state;
    /* the card's limit 500 first: a 100 jump is not flagged */
    innov_model_learning(500);
    assert_int_equal(ss_innovation_limit(&app.innovation, &innov_model), 500);
    innov_start();
    assert_int_equal(innov_step_limit_on_bus(), 500); /* the bus says which limit is in force */
    innov_stride(400000, 200000);
    innov_stride(400200, 200000); /* y 10100: 100 above the prediction */
    assert_false(innov_flagged(10100, 10000));
    /* mean 500 x 4096 / 1024 = 2000, then u = 100: 2000 - ((2000 - 1600) >> 2) = 1900 */
    assert_int_equal(app.innovation.mean_q4, 1900);

    /* 20 strides as predicted (|d| 0): the mean falls by a quarter each (1900 -> 1425 -> 1069
     * -> ... -> 81 after 11, the limit mean / 4 at the floor 20 from there; 7 after 20) */
    for (unsigned i = 0; i < 20u; i++) {
        innov_stride(400000, 200000);
        assert_false(innov_flagged(10000, 10000));
    }
    assert_int_equal(app.innovation.mean_q4, 7);
    assert_int_equal(ss_innovation_limit(&app.innovation, &innov_model), 20);
    memset(&bus, 0, sizeof bus);
    assert_int_equal(innov_step_limit_on_bus(), 20);
    innov_stride(400200, 200200); /* the same 100 jump: now above the learned limit */
    assert_true(innov_flagged(10100, 10100));
    /* u clipped at 20: 7 + ((320 - 7) >> 2) = 85, limit 21 */
    assert_int_equal(ss_innovation_limit(&app.innovation, &innov_model), 21);
    innov_stride(400000, 200000); /* 100 below: u 21, 85 + ((336 - 85) >> 2) = 147, limit 36 */
    assert_true(innov_flagged(10000, 10000));
    assert_int_equal(ss_innovation_limit(&app.innovation, &innov_model), 36);

    /* a gap skips the pair but keeps what was learned: the switch is the same */
    const int32_t mean = app.innovation.mean_q4;
    innov_gap();
    innov_stride(401000, 200000); /* y 10500: not compared */
    assert_false(innov_flagged(10500, 10000));
    assert_int_equal(app.innovation.mean_q4, mean);
    innov_stride(400080, 200000); /* y 10040: 40 above, flagged at 36 (the fixed 500: not) */
    assert_true(innov_flagged(10040, 10000));

    /* the same strides with the fixed card limit (floor 0): never flagged */
    memset(&bus, 0, sizeof bus);
    innov_model_init(4, 500);
    innov_start();
    innov_stride(400000, 200000);
    innov_stride(400200, 200000);
    assert_false(innov_flagged(10100, 10000));
    for (unsigned i = 0; i < 20u; i++) {
        innov_stride(400000, 200000);
        assert_false(innov_flagged(10000, 10000));
    }
    innov_stride(400200, 200000);
    assert_false(innov_flagged(10100, 10000));
    assert_int_equal(app.innovation.mean_q4, 0);
    assert_int_equal(innov_step_limit_on_bus(), 500);

    /* init starts again from the card's switch */
    innov_model_learning(500);
    assert_int_equal(app.innovation.mean_q4, 2000);

    /* bad learning fields are refused: the node runs in FAULT */
    innov_model.innovation_rate_shift = 9;
    const ss_app_config_t cfg = config();
    assert_false(ss_app_init(&app, &innov_model, &cfg));
    assert_int_equal(app.init_status, SS_MODEL_ERR_INNOVATION);
    assert_int_equal(app.innovation.mean_q4, 0);
}

/* A stride outside the trained region is judged but does not teach the limit, nor does the pair
 * after it: their |d| says more about the network than about the switch. */
static void test_innovation_learns_only_inside_the_trained_region(void **state)
{
    (void)state;
    innov_model_learning(500);
    innov_model.in_max[0] = 400600; /* a flight above 400.6 ms is outside the region */
    innov_start();
    innov_stride(400000, 200000);
    innov_stride(400000, 200000); /* |d| 0: the mean 2000 -> 1500, limit 375 */
    assert_int_equal(app.innovation.mean_q4, 1500);
    innov_stride(401000, 200000); /* y 10500, outside: flagged on 375, nothing learned */
    assert_true(innov_flagged(10500, 10000));
    assert_int_equal(app.innovation.mean_q4, 1500);
    innov_stride(400000, 200000); /* inside, but the stride before was not */
    assert_int_equal(app.innovation.mean_q4, 1500);
    innov_stride(400000, 200000); /* both inside: 1500 - 1500 / 4 */
    assert_int_equal(app.innovation.mean_q4, 1125);
}

static void test_innovation_needs_an_estimated_stride_before(void **state)
{
    (void)state;
    /* 7 inputs: a stride without history gets no estimate, and the stride after it has nothing
     * to compare with */
    innov_model_init(7, 50);
    innov_start();
    innov_stride(400000, 200000); /* stride 0: no history, timing only */
    assert_int_equal(count_id(SLIPSENSE_APEX_ESTIMATE_FRAME_ID), 0);
    innov_stride(401000, 200000); /* y 10500; stride 0 predicted nothing */
    assert_false(innov_flagged(10500, 10000));
    innov_stride(400000, 200000);
    assert_false(innov_flagged(10000, 10000));
    innov_stride(400200, 200000); /* 100 above */
    assert_true(innov_flagged(10100, 10000));
    assert_int_equal(count_id(SLIPSENSE_APEX_ESTIMATE_FRAME_ID), 3);

    innov_gap();
    innov_stride(400000, 200000); /* no history: timing only */
    assert_int_equal(count_id(SLIPSENSE_APEX_ESTIMATE_FRAME_ID), 3);
    /* consecutive with the stride before, which was not estimated: the prediction of the stride
     * before the gap (10000) is not used */
    innov_stride(400600, 200000); /* y 10300 */
    assert_int_equal(count_id(SLIPSENSE_APEX_ESTIMATE_FRAME_ID), 4);
    assert_false(innov_flagged(10300, 10000));
    innov_stride(400000, 200000);
    assert_false(innov_flagged(10000, 10000));
    innov_stride(400104, 200000); /* 52 above */
    assert_true(innov_flagged(10052, 10000));
}

/* ---- timing bias ---- */

/* The linked model with self-calibration on and known settings, its check standing in as the
 * bias network (its output need not be a bias: a reference filter fed the same inputs must agree
 * with the node all the same). */
static ss_model_t selfcal_model;

static int setup_selfcal(void **state)
{
    (void)state;
    memset(&bus, 0, sizeof bus);
    selfcal_model = ss_model_default;
    selfcal_model.selfcal_net = ss_model_default.check; /* whatever the linked model has */
    selfcal_model.selfcal_window = 8;
    selfcal_model.selfcal_clip_us = 32767;
    selfcal_model.selfcal_noise_us = 400;
    selfcal_model.selfcal_corner_raw[0] = 0; /* every estimate teaches unless a test says */
    selfcal_model.selfcal_corner_raw[1] = 0;
    const ss_app_config_t cfg = config();
    assert_true(ss_app_init(&app, &selfcal_model, &cfg));
    assert_int_equal(app.selfcal.state, SS_SELFCAL_LEARNING);
    return 0;
}

/* A TIMING_BIAS_COMMAND built with the generated pack and the frame check value, for a given
 * boot. */
static ss_can_frame_t bias_cmd_for_boot(uint8_t action, int16_t bias_us, uint8_t boot_id,
                                        uint8_t counter)
{
    struct slipsense_timing_bias_command_t m = {
        .action = action, .bias_sum = bias_us, .boot_id = boot_id, .counter = counter, .crc = 0};
    uint8_t d[8];
    assert_int_equal(slipsense_timing_bias_command_pack(d, &m, sizeof d), 8);
    d[7] = ss_frame_check_value(SLIPSENSE_TIMING_BIAS_COMMAND_FRAME_ID, d);
    return frame(SLIPSENSE_TIMING_BIAS_COMMAND_FRAME_ID, d, 8);
}

/* ... for the node under test's own boot. */
static ss_can_frame_t bias_cmd(uint8_t action, int16_t bias_us, uint8_t counter)
{
    return bias_cmd_for_boot(action, bias_us, app.cfg.boot_id, counter);
}

static struct slipsense_timing_bias_t decode_bias(const ss_can_frame_t *f)
{
    assert_non_null(f);
    check_crc(f);
    struct slipsense_timing_bias_t m;
    assert_int_equal(slipsense_timing_bias_unpack(&m, f->data, f->len), 0);
    return m;
}

static struct slipsense_timing_bias_t last_bias(void)
{
    return decode_bias(last_id(SLIPSENSE_TIMING_BIAS_FRAME_ID));
}

/* rx that must be answered with exactly one TIMING_BIAS, sent at once */
static struct slipsense_timing_bias_t command(ss_can_frame_t f)
{
    const unsigned before = bus.n;
    assert_int_equal(rx(f), SS_RX_ACCEPTED);
    assert_int_equal(bus.n, before + 1u);
    return decode_bias(&bus.frames[before]);
}

static void refused_command(ss_can_frame_t f)
{
    const unsigned before = bus.n;
    const uint32_t rejected = app.counters.cmd_rejected;
    const ss_selfcal_t c = app.selfcal;
    assert_int_equal(rx(f), SS_RX_REJECTED);
    assert_int_equal(bus.n, before);
    assert_int_equal(app.counters.cmd_rejected, rejected + 1u);
    assert_int_equal(app.selfcal.bias_q8, c.bias_q8);
    assert_int_equal(app.selfcal.n, c.n);
    assert_int_equal(app.selfcal.state, c.state);
}

static void test_timing_bias_after_each_estimate(void **state)
{
    (void)state;
    ss_app_on_edge(&app, 1000, false);
    poll(1000);
    uint32_t t = 1000;
    for (uint8_t k = 0; k < 5u; k++) {
        rx(leg_cmd(19000, 9500, (uint8_t)(k + 1u)));
        run_stride(t + 400000, t + 580000);
        t += 580000;
    }
    assert_int_equal(count_id(SLIPSENSE_APEX_ESTIMATE_FRAME_ID), 4); /* stride 0 has no history */
    assert_int_equal(count_id(SLIPSENSE_TIMING_BIAS_FRAME_ID), 4);
    unsigned seen = 0;
    for (unsigned i = 0; i < bus.n; i++) {
        if (bus.frames[i].id != SLIPSENSE_TIMING_BIAS_FRAME_ID) {
            continue;
        }
        assert_int_equal(bus.frames[i - 1u].id, SLIPSENSE_APEX_PREDICTION_FRAME_ID);
        assert_int_equal(bus.frames[i + 1u].id, SLIPSENSE_PHASE_TIMING_FRAME_ID);
        struct slipsense_apex_prediction_t pred;
        slipsense_apex_prediction_unpack(&pred, bus.frames[i - 1u].data, 8);
        const struct slipsense_timing_bias_t b = decode_bias(&bus.frames[i]);
        assert_int_equal(b.stride, pred.stride);
        assert_int_equal(b.stride, seen + 1u);
        assert_int_equal(b.counter, seen);
        /* a model that cannot self-calibrate: the configured 0, nothing averaged */
        assert_int_equal(b.state, SS_SELFCAL_UNAVAILABLE);
        assert_int_equal(b.bias_sum, 0);
        assert_int_equal(b.bias_std, 0xFFFF);
        assert_int_equal(b.strides, 0);
        seen++;
    }
    assert_int_equal(seen, 4);
}

/* Eight strides through the app, beside a reference filter fed what the app must feed it: the
 * strides learned. */
static unsigned learn_along_strides(ss_selfcal_t *out_ref)
{
    ss_selfcal_t ref;
    ss_selfcal_init(&ref, &selfcal_model, 0, false);
    ss_app_on_edge(&app, 1000, false);
    poll(1000);
    /* strides 0..1 on the boot default command, then commands from stride 2 on; stride 5 has a
     * bounce; stride 6 keeps stride 5's command (stale is fine) */
    static const uint32_t t_flight[] = {400000, 410000, 405000, 395000,
                                        402000, 398000, 401000, 404000};
    static const uint32_t t_stance[] = {180000, 176000, 182000, 179000,
                                        181000, 183000, 178000, 180500};
    static const bool clean[] = {false, false, false, true, true, false, true, true};
    uint32_t t = 1000, prev_stance = 0;
    uint16_t prev_phi = 19000, prev_leg = 10000;
    unsigned learned = 0;
    for (uint8_t k = 0; k < 8u; k++) {
        const uint16_t phi = (uint16_t)(18000u + 100u * k), leg = 9000;
        if (k >= 2u && k != 6u) {
            rx(leg_cmd(phi, leg, k));
        }
        const uint16_t used_phi = k < 2u ? 19000 : k == 6u ? 18500 : phi;
        const uint16_t used_leg = k < 2u ? 10000 : leg;
        const uint32_t td = t + t_flight[k], lo = td + t_stance[k];
        ss_app_on_edge(&app, td, true);
        if (k == 5u) {
            ss_app_on_edge(&app, td + 1000, false); /* a bounce, dropped with its partner */
            ss_app_on_edge(&app, td + 2000, true);
        }
        poll(td);
        ss_app_on_edge(&app, lo, false);
        poll(lo);
        if (k > 0u) {
            const int32_t raw[7] = {(int32_t)t_flight[k],
                                    (int32_t)t_stance[k],
                                    used_phi,
                                    used_leg,
                                    (int32_t)prev_stance,
                                    prev_phi,
                                    prev_leg};
            int32_t out[4];
            uint8_t st;
            ss_selfcal_estimate(&ref, &selfcal_model, raw, out, &st);
            const uint32_t updates = ref.updates;
            /* a clean stride outside the learn corner is taken unless the gate calls it an
             * outlier; others never are */
            const bool taken = ss_selfcal_observe(&ref, &selfcal_model, raw, out, clean[k]);
            assert_true(!taken || (clean[k] && ss_selfcal_learnable(&selfcal_model, out)));
            assert_int_equal(ref.updates, updates + (taken ? 1u : 0u));
            learned += taken;
            struct slipsense_apex_estimate_t est;
            const ss_can_frame_t *f = last_id(SLIPSENSE_APEX_ESTIMATE_FRAME_ID);
            slipsense_apex_estimate_unpack(&est, f->data, f->len);
            assert_int_equal(est.stride, k);
            assert_int_equal(est.xdot, out[0]);
            assert_int_equal(est.y, out[1]);
            assert_int_equal(est.status & (SS_MLP_STATUS_OUT_OF_REGION | SS_MLP_STATUS_SATURATED |
                                           SS_MLP_STATUS_INCONSISTENT),
                             st);
            const struct slipsense_timing_bias_t b = last_bias();
            assert_int_equal(b.stride, k);
            assert_int_equal(b.state, SS_SELFCAL_LEARNING);
            assert_int_equal(b.strides, learned);
            assert_int_equal(b.bias_sum, ss_selfcal_bias_us(&ref));
            assert_int_equal(b.bias_std, ss_selfcal_std_us(&ref));
        }
        t = lo;
        prev_stance = t_stance[k];
        prev_phi = used_phi;
        prev_leg = used_leg;
    }
    assert_int_equal(app.selfcal.n, learned);
    assert_int_equal(app.selfcal.skipped, ref.skipped);
    assert_int_equal(last_bias().bias_std, ss_selfcal_std_us(&ref));
    *out_ref = ref;
    return learned;
}

static void test_selfcal_learns_from_clean_strides_only(void **state)
{
    (void)state;
    ss_selfcal_t ref;
    assert_in_range(learn_along_strides(&ref), 1, 4); /* of the 4 clean strides */
    assert_true(ss_selfcal_bias_us(&ref) != 0);       /* it did move */
}

static void test_selfcal_learns_nothing_in_the_learn_corner(void **state)
{
    (void)state;
    selfcal_model.selfcal_corner_raw[0] = SS_MLP_XDOT_RAW_MAX; /* a corner over every estimate */
    selfcal_model.selfcal_corner_raw[1] = SS_MLP_Y_RAW_MAX;
    ss_selfcal_t ref;
    assert_int_equal(learn_along_strides(&ref), 0);
    assert_int_equal(app.selfcal.n, 0);
    assert_int_equal(ss_selfcal_bias_us(&ref), 0);
}

static void test_bias_commands_accepted(void **state)
{
    (void)state;
    /* freeze, from the host's bytes; the answer carries the last estimated stride (none: 0) */
    struct slipsense_timing_bias_t b =
        command(frame(SLIPSENSE_TIMING_BIAS_COMMAND_FRAME_ID, k_bias_freeze_py, 8));
    assert_int_equal(b.state, SS_SELFCAL_FROZEN);
    assert_int_equal(b.stride, 0);
    assert_int_equal(b.counter, 0);
    assert_int_equal(b.bias_sum, 0);
    assert_int_equal(b.bias_std, 0xFFFF);
    /* strides while frozen: nothing learned */
    ss_app_on_edge(&app, 1000, false);
    poll(1000);
    uint32_t t = 1000;
    for (uint8_t k = 0; k < 3u; k++) {
        rx(leg_cmd(19000, 9500, (uint8_t)(k + 1u)));
        run_stride(t + 400000, t + 580000);
        t += 580000;
    }
    b = last_bias();
    assert_int_equal(b.state, SS_SELFCAL_FROZEN);
    assert_int_equal(b.strides, 0);
    assert_int_equal(b.stride, 2);
    /* learn: the next clean stride is averaged */
    b = command(bias_cmd(SLIPSENSE_TIMING_BIAS_COMMAND_ACTION_LEARN_CHOICE, 0, 2));
    assert_int_equal(b.state, SS_SELFCAL_LEARNING);
    assert_int_equal(b.stride, 2);
    rx(leg_cmd(19000, 9500, 4));
    run_stride(t + 400000, t + 580000);
    t += 580000;
    assert_int_equal(last_bias().strides, 1);
    const int32_t learned = app.selfcal.bias_q8;
    /* set 1.234 ms, from the host's bytes: frozen, nothing averaged */
    b = command(frame(SLIPSENSE_TIMING_BIAS_COMMAND_FRAME_ID, k_bias_set_py, 8));
    assert_int_equal(b.state, SS_SELFCAL_FROZEN);
    assert_int_equal(b.bias_sum, 1234);
    assert_int_equal(b.strides, 0);
    assert_int_equal(b.bias_std, 0xFFFF);
    assert_int_equal(b.stride, 3);
    /* the next estimate is the network on the durations corrected by 1234 us */
    rx(leg_cmd(18000, 9000, 5));
    run_stride(t + 420000, t + 570000); /* T_f 420000, T_s 150000 */
    t += 570000;
    const int32_t fixed[7] = {420000 - 1234, 150000 + 1234, 18000, 9000,
                              180000 + 1234, 19000,         9500};
    int32_t out[4];
    uint8_t st;
    ss_mlp_infer(&selfcal_model, fixed, out, &st);
    struct slipsense_apex_estimate_t est;
    const ss_can_frame_t *f = last_id(SLIPSENSE_APEX_ESTIMATE_FRAME_ID);
    slipsense_apex_estimate_unpack(&est, f->data, f->len);
    assert_int_equal(est.xdot, out[0]);
    assert_int_equal(est.y, out[1]);
    assert_int_equal(est.status, st);
    assert_int_equal(last_bias().bias_sum, 1234);
    /* query: the state as it is */
    b = command(bias_cmd(SLIPSENSE_TIMING_BIAS_COMMAND_ACTION_QUERY_CHOICE, 999, 4));
    assert_int_equal(b.state, SS_SELFCAL_FROZEN);
    assert_int_equal(b.bias_sum, 1234);
    assert_int_equal(b.stride, 4);
    /* reset: the configured start value (0), learning, nothing averaged */
    b = command(bias_cmd(SLIPSENSE_TIMING_BIAS_COMMAND_ACTION_RESET_CHOICE, 0, 5));
    assert_int_equal(b.state, SS_SELFCAL_LEARNING);
    assert_int_equal(b.bias_sum, 0);
    assert_int_equal(b.strides, 0);
    assert_true(learned != 0);
    /* set clamps to +-20 ms; counters may jump anywhere but back to the last one */
    b = command(bias_cmd(SLIPSENSE_TIMING_BIAS_COMMAND_ACTION_SET_CHOICE, -32768, 12));
    assert_int_equal(b.bias_sum, -SS_SELFCAL_MAX_BIAS_US);
    b = command(bias_cmd(SLIPSENSE_TIMING_BIAS_COMMAND_ACTION_QUERY_CHOICE, 0, 11));
    assert_int_equal(app.counters.bias_cmd_accepted, 7);
    assert_int_equal(app.counters.cmd_rejected, 0);
    assert_int_equal(app.counters.cmd_accepted, 5); /* the leg commands, counted apart */
}

static void test_bias_commands_rejected(void **state)
{
    (void)state;
    command(bias_cmd(SLIPSENSE_TIMING_BIAS_COMMAND_ACTION_FREEZE_CHOICE, 0, 1));
    /* a repeated counter: the same frame again, or another action with it */
    refused_command(bias_cmd(SLIPSENSE_TIMING_BIAS_COMMAND_ACTION_FREEZE_CHOICE, 0, 1));
    refused_command(bias_cmd(SLIPSENSE_TIMING_BIAS_COMMAND_ACTION_LEARN_CHOICE, 0, 1));
    /* bad check value: flipped Crc, flipped payload */
    ss_can_frame_t f = bias_cmd(SLIPSENSE_TIMING_BIAS_COMMAND_ACTION_LEARN_CHOICE, 0, 2);
    f.data[7] ^= 0x01;
    refused_command(f);
    f = bias_cmd(SLIPSENSE_TIMING_BIAS_COMMAND_ACTION_SET_CHOICE, 100, 2);
    f.data[1] ^= 0x40;
    refused_command(f);
    /* unknown actions, with a right check value and a fresh counter */
    refused_command(bias_cmd(5, 0, 2));
    refused_command(bias_cmd(7, 0, 3));
    /* short and overlong frames */
    f = bias_cmd(SLIPSENSE_TIMING_BIAS_COMMAND_ACTION_LEARN_CHOICE, 0, 2);
    f.len = 7;
    refused_command(f);
    f.len = 0;
    refused_command(f);
    f.len = 200;
    refused_command(f);
    assert_int_equal(app.selfcal.state, SS_SELFCAL_FROZEN);
    assert_int_equal(app.counters.cmd_rejected, 9);
    assert_int_equal(app.counters.bias_cmd_accepted, 1);
    /* none of them used up counter 2 */
    f.len = 8;
    assert_int_equal(command(f).state, SS_SELFCAL_LEARNING);
    poll(0);
    struct slipsense_node_counters_t nc;
    const ss_can_frame_t *c = last_id(SLIPSENSE_NODE_COUNTERS_FRAME_ID);
    slipsense_node_counters_unpack(&nc, c->data, c->len);
    assert_int_equal(nc.cmd_rejected, 9);
}

static void test_bias_commands_of_another_boot_change_nothing(void **state)
{
    (void)state;
    assert_int_equal(app.cfg.boot_id, 42);
    /* this boot's set: 1.5 ms, frozen */
    assert_int_equal(
        command(bias_cmd(SLIPSENSE_TIMING_BIAS_COMMAND_ACTION_SET_CHOICE, 1500, 1)).bias_sum, 1500);
    /* the next counter, a valid Crc, another boot: a recorded "reset", "learn" and "set" */
    refused_command(bias_cmd_for_boot(SLIPSENSE_TIMING_BIAS_COMMAND_ACTION_RESET_CHOICE, 0, 41, 2));
    refused_command(bias_cmd_for_boot(SLIPSENSE_TIMING_BIAS_COMMAND_ACTION_LEARN_CHOICE, 0, 7, 3));
    for (uint8_t c = 4; c < 16; c++) { /* a whole recorded run of another boot */
        refused_command(
            bias_cmd_for_boot(SLIPSENSE_TIMING_BIAS_COMMAND_ACTION_SET_CHOICE, -900, 43, c));
    }
    refused_command(bias_cmd_for_boot(SLIPSENSE_TIMING_BIAS_COMMAND_ACTION_QUERY_CHOICE, 0, 0, 0));
    assert_int_equal(app.selfcal.state, SS_SELFCAL_FROZEN);
    assert_int_equal(ss_selfcal_bias_us(&app.selfcal), 1500);
    assert_int_equal(app.counters.cmd_rejected, 15);
    assert_int_equal(app.counters.bias_cmd_accepted, 1);
    /* they left the counter alone: this boot's counter 2 is still new */
    const struct slipsense_timing_bias_t b =
        command(bias_cmd(SLIPSENSE_TIMING_BIAS_COMMAND_ACTION_RESET_CHOICE, 0, 2));
    assert_int_equal(b.state, SS_SELFCAL_LEARNING);
    assert_int_equal(b.bias_sum, 0);
    assert_int_equal(app.counters.cmd_rejected, 15);
    poll(0);
    struct slipsense_node_counters_t nc;
    const ss_can_frame_t *c = last_id(SLIPSENSE_NODE_COUNTERS_FRAME_ID);
    slipsense_node_counters_unpack(&nc, c->data, c->len);
    assert_int_equal(nc.cmd_rejected, 15);
}

static void test_configured_bias(void **state)
{
    (void)state;
    ss_app_config_t cfg = config();
    cfg.timing_bias_us = SS_SELFCAL_MAX_BIAS_US + 1;
    assert_false(ss_app_init(&app, &model, &cfg));
    assert_int_equal(app.init_status, SS_APP_ERR_CONFIG);
    cfg.timing_bias_us = -SS_SELFCAL_MAX_BIAS_US - 1;
    assert_false(ss_app_init(&app, &model, &cfg));
    cfg.timing_bias_us = -SS_SELFCAL_MAX_BIAS_US;
    assert_true(ss_app_init(&app, &model, &cfg));
    /* a model that cannot learn still applies the configured bias */
    cfg.timing_bias_us = 1500;
    cfg.timing_bias_frozen = true;
    assert_true(ss_app_init(&app, &model, &cfg));
    ss_app_on_edge(&app, 1000, false);
    poll(1000);
    rx(leg_cmd(19000, 9500, 1));
    run_stride(401000, 581000);
    rx(leg_cmd(18000, 9000, 2));
    run_stride(1001000, 1151000);
    const int32_t fixed[7] = {420000 - 1500, 150000 + 1500, 18000, 9000,
                              180000 + 1500, 19000,         9500};
    int32_t out[4];
    uint8_t st;
    ss_mlp_infer(&model, fixed, out, &st);
    struct slipsense_apex_estimate_t est;
    const ss_can_frame_t *f = last_id(SLIPSENSE_APEX_ESTIMATE_FRAME_ID);
    slipsense_apex_estimate_unpack(&est, f->data, f->len);
    assert_int_equal(est.xdot, out[0]);
    assert_int_equal(est.y, out[1]);
    const struct slipsense_timing_bias_t b = last_bias();
    assert_int_equal(b.bias_sum, 1500);
    assert_int_equal(b.state, SS_SELFCAL_UNAVAILABLE);
    /* a learning model started frozen at its configured value */
    selfcal_model = ss_model_default;
    selfcal_model.selfcal_net = ss_model_default.check; /* whatever the linked model has */
    selfcal_model.selfcal_window = 8;
    selfcal_model.selfcal_clip_us = 1000;
    assert_true(ss_app_init(&app, &selfcal_model, &cfg));
    assert_int_equal(command(bias_cmd(0, 0, 0)).state, SS_SELFCAL_FROZEN);
    assert_int_equal(last_bias().bias_sum, 1500);
}

static void test_bad_model_answers_unavailable(void **state)
{
    (void)state;
    ss_model_t bad = model;
    bad.selfcal_window = 2000;
    const ss_app_config_t cfg = config();
    assert_false(ss_app_init(&app, &bad, &cfg));
    assert_int_equal(app.init_status, SS_MODEL_ERR_SELFCAL);
    const struct slipsense_timing_bias_t b = command(bias_cmd(1, 0, 9));
    assert_int_equal(b.state, SS_SELFCAL_UNAVAILABLE);
}

/* ---- TIMING_BIAS.Implausible ---- */

/* A hand-made self-calibrating model (as in test_selfcal.c): its bias network maps t_flight and
 * t_stance to x = raw - offset exactly (offsets 400000 and 180000 us) and gives e = (x0 - x1) / 2,
 * so a stride of T_f = 400000 + b, T_s = 180000 - b, corrected by c, measures the bias sum as
 * c + e = b exactly. The estimator is one zero layer (its outputs are its offsets), no check. */
#define FLOOR_FLIGHT_US 400000
#define FLOOR_STANCE_US 180000
static _Alignas(4) const int16_t floor_bias_w[8] = {1, -1, 0, 0, 0, 0, 0, 0};
static const int32_t floor_bias_b[1] = {0};
static const ss_dense_t floor_bias_layer = {8, 1, floor_bias_w, floor_bias_b, 1, 1, 0};
static _Alignas(4) const int16_t floor_est_w[4 * 8] = {0};
static const int32_t floor_est_b[4] = {0, 0, 0, 0};
static const ss_dense_t floor_est_layer = {8, 4, floor_est_w, floor_est_b, 1, 1, 0};
static ss_model_t floor_bias_net;
static ss_model_t floor_model;
static uint32_t floor_t;      /* the last liftoff */
static uint8_t floor_counter; /* the last LEG_COMMAND counter */

/* The node on the hand-made model, with this floor and start bias, at its first liftoff. */
static void floor_node(int32_t floor_us, int32_t start_us)
{
    memset(&bus, 0, sizeof bus);
    memset(&floor_bias_net, 0, sizeof floor_bias_net);
    floor_bias_net.model_id = 0x0B1Au;
    floor_bias_net.n_inputs = 7;
    floor_bias_net.n_layers = 1;
    floor_bias_net.layers = &floor_bias_layer;
    for (unsigned k = 0; k < 7u; k++) {
        floor_bias_net.in_offset[k] = k == 0u ? FLOOR_FLIGHT_US : k == 1u ? FLOOR_STANCE_US : 0;
        floor_bias_net.in_mult[k] = k < 2u ? 2 : 0; /* shift 1: raw - offset exactly */
        floor_bias_net.in_shift[k] = 1;
        floor_bias_net.in_min[k] = INT32_MIN;
        floor_bias_net.in_max[k] = INT32_MAX;
    }
    floor_bias_net.out_mult[0] = 2; /* out = y */
    floor_bias_net.out_shift[0] = 1;
    floor_model = floor_bias_net;
    floor_model.model_id = 0x0B1Bu;
    floor_model.layers = &floor_est_layer;
    for (unsigned k = 0; k < 4u; k++) {
        floor_model.out_mult[k] = 2;
        floor_model.out_shift[k] = 1;
        floor_model.out_offset[k] = 10000;
    }
    floor_model.selfcal_net = &floor_bias_net;
    floor_model.selfcal_window = 16;
    floor_model.selfcal_clip_us = 5000;
    floor_model.selfcal_noise_us = 400;
    assert_int_equal(ss_model_check(&floor_model), SS_MODEL_OK);
    ss_app_config_t cfg = config();
    cfg.timing_bias_floor_us = floor_us;
    cfg.timing_bias_us = start_us;
    assert_true(ss_app_init(&app, &floor_model, &cfg));
    assert_int_equal(app.selfcal.state, SS_SELFCAL_LEARNING);
    floor_t = 1000;
    floor_counter = 0;
    assert_true(ss_app_on_edge(&app, floor_t, false));
    poll(floor_t);
}

/* One clean stride (a fresh command, never the boot default) through a switch of bias sum b;
 * the bus holds only its frames. */
static void floor_run(int32_t b_us)
{
    bus.n = 0;
    floor_counter = (uint8_t)((floor_counter + 1u) & 0x0Fu);
    assert_int_equal(rx(leg_cmd(19000, 9500, floor_counter)), SS_RX_ACCEPTED);
    const uint32_t t_f = (uint32_t)(FLOOR_FLIGHT_US + b_us);
    const uint32_t t_s = (uint32_t)(FLOOR_STANCE_US - b_us);
    run_stride(floor_t + t_f, floor_t + t_f + t_s);
    floor_t += t_f + t_s;
}

/* ... after the first: its TIMING_BIAS (the first stride, without history, has none). */
static struct slipsense_timing_bias_t floor_stride(int32_t b_us)
{
    floor_run(b_us);
    assert_int_equal(count_id(SLIPSENSE_TIMING_BIAS_FRAME_ID), 1);
    const struct slipsense_timing_bias_t m = last_bias();
    assert_int_equal(m.bias_sum, ss_selfcal_bias_us(&app.selfcal));
    return m;
}

static void test_implausible_once_a_sum_below_the_floor_is_learned(void **state)
{
    (void)state;
    floor_node(-200, 0);
    floor_run(-150); /* no history: nothing estimated or learned */
    assert_int_equal(count_id(SLIPSENSE_TIMING_BIAS_FRAME_ID), 0);
    /* -0.15 ms learned: above the floor */
    for (unsigned k = 1; k <= 20u; k++) {
        const struct slipsense_timing_bias_t m = floor_stride(-150);
        assert_int_equal(m.strides, k > 16u ? 16u : k);
        assert_true(m.bias_sum <= 0 && m.bias_sum >= -150);
        assert_int_equal(m.implausible, 0);
    }
    /* the switch moves to -0.6 ms: set once the learned sum is below -200 us, never before */
    bool seen_below = false;
    for (unsigned k = 0; k < 60u; k++) {
        const struct slipsense_timing_bias_t m = floor_stride(-600);
        assert_int_equal(m.implausible, m.bias_sum < -200 ? 1 : 0);
        assert_true(!seen_below || m.implausible == 1); /* the average only falls */
        seen_below = seen_below || m.implausible == 1;
    }
    assert_true(seen_below);
    assert_true(last_bias().bias_sum < -550);
    /* a query's answer says the same */
    struct slipsense_timing_bias_t m =
        command(bias_cmd(SLIPSENSE_TIMING_BIAS_COMMAND_ACTION_QUERY_CHOICE, 0, 1));
    assert_int_equal(m.implausible, SLIPSENSE_TIMING_BIAS_IMPLAUSIBLE_BELOW_FLOOR_CHOICE);
    /* set -1 ms: nothing learned (Strides 0), so not implausible, frozen strides included */
    m = command(bias_cmd(SLIPSENSE_TIMING_BIAS_COMMAND_ACTION_SET_CHOICE, -1000, 2));
    assert_int_equal(m.bias_sum, -1000);
    assert_int_equal(m.strides, 0);
    assert_int_equal(m.implausible, 0);
    m = floor_stride(-1000);
    assert_int_equal(m.state, SS_SELFCAL_FROZEN);
    assert_int_equal(m.strides, 0);
    assert_int_equal(m.implausible, 0);
    /* learning again: the first stride it averages makes -1 ms a learned sum */
    m = command(bias_cmd(SLIPSENSE_TIMING_BIAS_COMMAND_ACTION_LEARN_CHOICE, 0, 3));
    assert_int_equal(m.implausible, 0);
    m = floor_stride(-1000);
    assert_int_equal(m.strides, 1);
    assert_int_equal(m.bias_sum, -1000);
    assert_int_equal(m.implausible, 1);
    /* reset: back to the configured 0, nothing averaged */
    m = command(bias_cmd(SLIPSENSE_TIMING_BIAS_COMMAND_ACTION_RESET_CHOICE, 0, 4));
    assert_int_equal(m.strides, 0);
    assert_int_equal(m.implausible, 0);
}

static void test_implausible_only_strictly_below_the_floor(void **state)
{
    (void)state;
    /* a configured start of -200 us, learned as -200 us: on the floor, not below it */
    floor_node(-200, -200);
    assert_int_equal(command(bias_cmd(0, 0, 1)).implausible, 0); /* Strides 0 */
    floor_run(-200);
    for (unsigned k = 0; k < 5u; k++) {
        const struct slipsense_timing_bias_t m = floor_stride(-200);
        assert_int_equal(m.bias_sum, -200);
        assert_true(m.strides > 0u);
        assert_int_equal(m.implausible, 0);
    }
    /* one microsecond lower: below it, once a stride is averaged */
    floor_node(-200, -201);
    const struct slipsense_timing_bias_t before = command(bias_cmd(0, 0, 1));
    assert_int_equal(before.bias_sum, -201);
    assert_int_equal(before.strides, 0);
    assert_int_equal(before.implausible, 0);
    floor_run(-201);
    const struct slipsense_timing_bias_t m = floor_stride(-201);
    assert_int_equal(m.bias_sum, -201);
    assert_int_equal(m.strides, 1);
    assert_int_equal(m.implausible, 1);
}

static void test_implausible_never_without_a_floor(void **state)
{
    (void)state;
    floor_node(0, 0);
    floor_run(-600);
    for (unsigned k = 0; k < 60u; k++) {
        assert_int_equal(floor_stride(-600).implausible, 0);
    }
    assert_true(last_bias().bias_sum < -550); /* learned all the same */
    assert_true(last_bias().strides > 0u);
}

static void test_bias_floor_config(void **state)
{
    (void)state;
    ss_app_config_t cfg = config();
    assert_int_equal(cfg.timing_bias_floor_us, 0); /* the default: no check */
    cfg.timing_bias_floor_us = 1;
    assert_false(ss_app_init(&app, &model, &cfg));
    assert_int_equal(app.init_status, SS_APP_ERR_CONFIG);
    cfg.timing_bias_floor_us = -SS_SELFCAL_MAX_BIAS_US - 1;
    assert_false(ss_app_init(&app, &model, &cfg));
    assert_int_equal(app.init_status, SS_APP_ERR_CONFIG);
    cfg.timing_bias_floor_us = -SS_SELFCAL_MAX_BIAS_US;
    assert_true(ss_app_init(&app, &model, &cfg));
    cfg.timing_bias_floor_us = SS_MODEL_DEFAULT_BIAS_FLOOR_US; /* the exporter's, for L = 1 m */
    assert_int_equal(cfg.timing_bias_floor_us, -200);
    assert_true(ss_app_init(&app, &model, &cfg));
    assert_int_equal(bus.n, 0);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test_setup(test_python_encoded_commands_accepted, setup),
        cmocka_unit_test_setup(test_c_packs_checked_frames_like_python, setup),
        cmocka_unit_test_setup(test_bad_crc_rejected, setup),
        cmocka_unit_test_setup(test_wrong_length_rejected, setup),
        cmocka_unit_test_setup(test_stale_counter_rejected, setup),
        cmocka_unit_test_setup(test_counter_resyncs_after_a_long_loss, setup),
        cmocka_unit_test_setup(test_commands_of_another_boot_never_steer, setup),
        cmocka_unit_test_setup(test_out_of_range_rejected, setup),
        cmocka_unit_test_setup(test_unknown_and_foreign_frames, setup),
        cmocka_unit_test_setup(test_heartbeat_period, setup),
        cmocka_unit_test_setup(test_heartbeat_across_timer_wrap_and_late_poll, setup),
        cmocka_unit_test_setup(test_estimate_frames_at_liftoff, setup),
        cmocka_unit_test_setup(test_no_command_since_boot_flagged, setup),
        cmocka_unit_test_setup(test_debounce_flag_reaches_estimate_and_counters, setup),
        cmocka_unit_test_setup(test_stuck_switch_fault_state, setup),
        cmocka_unit_test_setup(test_rx_lost_goes_out_with_every_heartbeat, setup),
        cmocka_unit_test_setup(test_identity_goes_out_with_every_heartbeat, setup),
        cmocka_unit_test_setup(test_identity_of_a_rejected_model, setup),
        cmocka_unit_test_setup(test_tx_dropped_counted, setup),
        cmocka_unit_test_setup(test_ring_overflow_resyncs, setup),
        cmocka_unit_test_setup(test_missing_edge_gap_gets_no_false_history, setup),
        cmocka_unit_test_setup(test_bad_model_runs_in_fault, setup),
        cmocka_unit_test_setup(test_bad_config_refused, setup),
        cmocka_unit_test_setup(test_innovation_flags_a_jump_from_the_prediction, setup),
        cmocka_unit_test_setup(test_innovation_off_or_within_the_limit, setup),
        cmocka_unit_test_setup(test_innovation_needs_an_estimated_stride_before, setup),
        cmocka_unit_test_setup(test_innovation_learned_limit_tightens_on_a_clean_switch, setup),
        cmocka_unit_test_setup(test_innovation_learns_only_inside_the_trained_region, setup),
        cmocka_unit_test_setup(test_timing_bias_after_each_estimate, setup),
        cmocka_unit_test_setup(test_selfcal_learns_from_clean_strides_only, setup_selfcal),
        cmocka_unit_test_setup(test_selfcal_learns_nothing_in_the_learn_corner, setup_selfcal),
        cmocka_unit_test_setup(test_bias_commands_accepted, setup_selfcal),
        cmocka_unit_test_setup(test_bias_commands_rejected, setup_selfcal),
        cmocka_unit_test_setup(test_bias_commands_of_another_boot_change_nothing, setup_selfcal),
        cmocka_unit_test_setup(test_configured_bias, setup),
        cmocka_unit_test_setup(test_bad_model_answers_unavailable, setup),
        cmocka_unit_test(test_implausible_once_a_sum_below_the_floor_is_learned),
        cmocka_unit_test(test_implausible_only_strictly_below_the_floor),
        cmocka_unit_test(test_implausible_never_without_a_floor),
        cmocka_unit_test_setup(test_bias_floor_config, setup),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
