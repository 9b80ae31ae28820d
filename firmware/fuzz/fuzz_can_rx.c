/* Harness (1): CAN frame decoding and the command handler. Arbitrary frames (any identifier, any
 * length byte, any data) interleaved with polls and edges, fed to a whole node.
 *
 * Input: 2 config bytes, 4 bytes of send-refusal mask, then ops until the input ends:
 *   op & 3 == 0, 1: a frame: selector, id (per selector), length byte, 8 data bytes;
 *                   selector 0 with bit 5 is a TIMING_BIAS_COMMAND instead of a LEG_COMMAND;
 *                   selector bit 3 writes the right check value into byte 7 (so that the fuzzer
 *                   gets past the CRC to the counter and range checks), bit 4 sets the counter
 *                   to the next one expected, bit 6 the command's BootId to the node's.
 *   op & 3 == 2:    a poll, 2 or 4 bytes of time step;
 *   op & 3 == 3:    an edge after a 2-byte time step (x16 us), then a poll; op bit 3 repeats the
 *                   previous level (a missing edge) instead of toggling it.
 * Besides the node's frame checks (fuzz_node.h), each received frame must follow
 * docs/firmware.md's rules exactly: a LEG_COMMAND is accepted iff length 8, check value right,
 * BootId the node's own, counter 1..8 ahead of the last accepted one (or, further off, exactly one ahead of the previous
 * checked command's counter that was also outside that window: a resynchronisation), PhiTd in
 * 1..31415 and LegLengthTd in
 * 1..leg_length_max_raw; then it is the active command, else the active command is unchanged.
 * A TIMING_BIAS_COMMAND is accepted iff length 8, check value right, BootId the node's own,
 * counter other than the last accepted one's and Action 0..4; then the filter moves as docs/firmware.md says (query: not at
 * all; learn / freeze: only the state; reset: the start value, nothing averaged, learning; set:
 * the clamped value, nothing averaged, frozen; an unavailable filter stays unavailable) and one
 * TIMING_BIAS answers it; else nothing changes and nothing is sent. Other DBC frames are
 * ignored, other identifiers are unknown. */
#include <string.h>

#include "fuzz_node.h"
#include "fuzz_util.h"

static const uint32_t k_dbc_ids[] = {
    SLIPSENSE_SIM_CONTACT_EDGE_FRAME_ID, SLIPSENSE_SIM_CLOCK_FRAME_ID,
    SLIPSENSE_LEG_COMMAND_FRAME_ID,      SLIPSENSE_TIMING_BIAS_COMMAND_FRAME_ID,
    SLIPSENSE_APEX_ESTIMATE_FRAME_ID,    SLIPSENSE_APEX_PREDICTION_FRAME_ID,
    SLIPSENSE_PHASE_TIMING_FRAME_ID,     SLIPSENSE_TIMING_BIAS_FRAME_ID,
    SLIPSENSE_NODE_STATUS_FRAME_ID,      SLIPSENSE_NODE_COUNTERS_FRAME_ID,
    SLIPSENSE_NODE_RX_FRAME_ID,          SLIPSENSE_NODE_IDENTITY_FRAME_ID,
    SLIPSENSE_SIM_TRUTH_APEX_FRAME_ID,
};
#define N_DBC_IDS (sizeof k_dbc_ids / sizeof k_dbc_ids[0])

static bool in_dbc(uint32_t id)
{
    for (size_t k = 0; k < N_DBC_IDS; k++) {
        if (k_dbc_ids[k] == id) {
            return true;
        }
    }
    return false;
}

typedef struct {
    bool have_counter;
    uint8_t last_counter;
    bool have_outside;
    uint8_t outside_counter;
    bool have_bias_counter;
    uint8_t bias_counter;
} cmd_model_t;

/* The acceptance rule of docs/firmware.md, from the DBC-generated unpack. */
static bool should_accept(const ss_fuzz_node_t *n, cmd_model_t *cm, const ss_can_frame_t *f,
                          struct slipsense_leg_command_t *m)
{
    if (f->id != SLIPSENSE_LEG_COMMAND_FRAME_ID || f->len != 8u) {
        return false;
    }
    if (slipsense_leg_command_unpack(m, f->data, f->len) != 0) {
        return false;
    }
    if (m->crc != ss_fuzz_check_value(f->id, f->data)) {
        return false;
    }
    if (m->boot_id != n->app.cfg.boot_id) {
        return false;
    }
    if (cm->have_counter) {
        const unsigned adv = (unsigned)(m->counter - cm->last_counter) & 0x0Fu;
        if (adv < 1u) {
            return false;
        }
        if (adv > 8u) {
            const bool follows =
                cm->have_outside && m->counter == ((cm->outside_counter + 1u) & 0x0Fu);
            cm->have_outside = true;
            cm->outside_counter = m->counter;
            if (!follows) {
                return false;
            }
        }
    }
    return m->phi_td >= 1u && m->phi_td <= 31415u && m->leg_length_td >= 1u &&
           m->leg_length_td <= n->app.cfg.leg_length_max_raw;
}

static bool should_accept_bias(const ss_fuzz_node_t *n, const cmd_model_t *cm,
                               const ss_can_frame_t *f, struct slipsense_timing_bias_command_t *m)
{
    if (f->id != SLIPSENSE_TIMING_BIAS_COMMAND_FRAME_ID || f->len != 8u ||
        slipsense_timing_bias_command_unpack(m, f->data, f->len) != 0) {
        return false;
    }
    if (m->crc != ss_fuzz_check_value(f->id, f->data)) {
        return false;
    }
    if (m->boot_id != n->app.cfg.boot_id) {
        return false;
    }
    if (cm->have_bias_counter && m->counter == cm->bias_counter) {
        return false;
    }
    return m->action <= 4u;
}

/* The filter after an accepted command, from the one before (docs/firmware.md). */
static ss_selfcal_t bias_after(ss_selfcal_t c, const struct slipsense_timing_bias_command_t *m)
{
    const bool available = c.state != SS_SELFCAL_UNAVAILABLE;
    switch (m->action) {
    case 1: c.state = available ? SS_SELFCAL_LEARNING : c.state; break;
    case 2: c.state = available ? SS_SELFCAL_FROZEN : c.state; break;
    case 3:
        c.bias_q8 = c.initial_q8;
        c.prior_q8 = c.initial_q8;
        c.n = 0;
        c.state = available ? SS_SELFCAL_LEARNING : c.state;
        break;
    case 4: {
        const int32_t v = m->bias_sum;
        c.bias_q8 = (v > 20000 ? 20000 : v < -20000 ? -20000 : v) * 256;
        c.prior_q8 = c.bias_q8;
        c.n = 0;
        c.state = available ? SS_SELFCAL_FROZEN : c.state;
        break;
    }
    default: break;
    }
    return c;
}

/* Field by field: a struct copy need not keep its padding. */
static bool same_filter(const ss_selfcal_t *a, const ss_selfcal_t *b)
{
    return a->bias_q8 == b->bias_q8 && a->prior_q8 == b->prior_q8 &&
           a->initial_q8 == b->initial_q8 && a->n == b->n && a->window == b->window &&
           a->clip_us == b->clip_us && a->noise_us == b->noise_us && a->state == b->state &&
           a->updates == b->updates && a->skipped == b->skipped;
}

static void rx_op(ss_fuzz_node_t *n, cmd_model_t *cm, ss_fuzz_in_t *in)
{
    const uint32_t sel = ss_fuzz_take(in, 1);
    ss_can_frame_t f;
    memset(&f, 0, sizeof f);
    switch (sel & 3u) {
    case 0:
        f.id =
            (sel & 32u) ? SLIPSENSE_TIMING_BIAS_COMMAND_FRAME_ID : SLIPSENSE_LEG_COMMAND_FRAME_ID;
        break;
    case 1: f.id = k_dbc_ids[ss_fuzz_take(in, 1) % N_DBC_IDS]; break;
    case 2: f.id = ss_fuzz_take(in, 2); break;
    default: f.id = ss_fuzz_take(in, 4); break;
    }
    const uint32_t len = ss_fuzz_take(in, 1);
    f.len = (uint8_t)((sel & 4u) ? len : len % 9u);
    for (unsigned k = 0; k < 8u; k++) {
        f.data[k] = (uint8_t)ss_fuzz_take(in, 1);
    }
    if ((sel & 64u) && (f.id == SLIPSENSE_LEG_COMMAND_FRAME_ID ||
                        f.id == SLIPSENSE_TIMING_BIAS_COMMAND_FRAME_ID)) {
        f.data[5] = n->app.cfg.boot_id; /* BootId is bits 40..47 of both commands: the node's */
    }
    if (sel & 16u) { /* Counter is bits 48..51 of both commands */
        const bool bias = f.id == SLIPSENSE_TIMING_BIAS_COMMAND_FRAME_ID;
        if (bias ? cm->have_bias_counter : cm->have_counter) {
            const uint8_t last = bias ? cm->bias_counter : cm->last_counter;
            f.data[6] = (uint8_t)((f.data[6] & 0xF0u) | ((last + 1u) & 0x0Fu));
        }
    }
    if (sel & 8u) {
        f.data[7] = ss_fuzz_check_value(f.id, f.data);
    }

    struct slipsense_leg_command_t m;
    struct slipsense_timing_bias_command_t bm;
    const bool accept_bias = should_accept_bias(n, cm, &f, &bm);
    const bool accept = accept_bias || should_accept(n, cm, &f, &m);
    const ss_leg_cmd_t before = n->app.active;
    const ss_selfcal_t bias_before = n->app.selfcal;
    const ss_app_counters_t cnt = n->app.counters;
    const uint32_t sent = n->n_sent;
    const ss_rx_result_t r = ss_fuzz_node_rx(n, &f);

    SS_FUZZ_CHECK(n->n_sent == sent + (accept_bias ? 1u : 0u),
                  "%u frames sent from ss_app_on_can_rx", (unsigned)(n->n_sent - sent));
    SS_FUZZ_CHECK((r == SS_RX_ACCEPTED) == accept, "id 0x%x len %u: result %d, rule says %d",
                  (unsigned)f.id, f.len, (int)r, (int)accept);
    if (accept_bias) {
        const ss_selfcal_t want = bias_after(bias_before, &bm);
        SS_FUZZ_CHECK(same_filter(&want, &n->app.selfcal),
                      "action %u: filter state %u n %u bias %d, rule says %u %u %d", bm.action,
                      n->app.selfcal.state, n->app.selfcal.n, (int)n->app.selfcal.bias_q8,
                      want.state, want.n, (int)want.bias_q8);
        SS_FUZZ_CHECK(memcmp(&before, &n->app.active, sizeof before) == 0,
                      "a timing-bias command changed the leg command");
        SS_FUZZ_CHECK(n->app.counters.cmd_accepted == cnt.cmd_accepted &&
                          n->app.counters.bias_cmd_accepted == cnt.bias_cmd_accepted + 1u,
                      "accepted counts");
        cm->have_bias_counter = true;
        cm->bias_counter = bm.counter;
        return;
    }
    SS_FUZZ_CHECK(same_filter(&bias_before, &n->app.selfcal),
                  "a refused or other frame moved the timing-bias filter");
    if (accept) {
        SS_FUZZ_CHECK(n->app.active.phi_raw == m.phi_td &&
                          n->app.active.leg_length_raw == m.leg_length_td,
                      "accepted command not active");
        SS_FUZZ_CHECK(n->app.counters.cmd_accepted == cnt.cmd_accepted + 1u, "CmdAccepted");
        cm->have_counter = true;
        cm->last_counter = m.counter;
        cm->have_outside = false;
        return;
    }
    SS_FUZZ_CHECK(memcmp(&before, &n->app.active, sizeof before) == 0,
                  "a refused frame changed the active command");
    SS_FUZZ_CHECK(n->app.counters.cmd_accepted == cnt.cmd_accepted, "CmdAccepted moved");
    if (f.id == SLIPSENSE_LEG_COMMAND_FRAME_ID || f.id == SLIPSENSE_TIMING_BIAS_COMMAND_FRAME_ID) {
        SS_FUZZ_CHECK(r == SS_RX_REJECTED, "bad command 0x%x: result %d", (unsigned)f.id, (int)r);
        SS_FUZZ_CHECK(n->app.counters.cmd_rejected == cnt.cmd_rejected + 1u, "CmdRejected");
    } else if (in_dbc(f.id) && f.len <= 8u) {
        SS_FUZZ_CHECK(r == SS_RX_IGNORED, "DBC frame 0x%x: result %d", (unsigned)f.id, (int)r);
    } else if (!in_dbc(f.id)) {
        SS_FUZZ_CHECK(r == SS_RX_UNKNOWN, "id 0x%x: result %d", (unsigned)f.id, (int)r);
        SS_FUZZ_CHECK(n->app.counters.rx_unknown == cnt.rx_unknown + 1u, "RxUnknown");
    } else {
        SS_FUZZ_CHECK(r == SS_RX_UNKNOWN || r == SS_RX_IGNORED, "len %u: result %d", f.len, (int)r);
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static ss_fuzz_node_t node; /* static: the app is large; reset by init each run */
    ss_fuzz_in_t in = {data, size, 0};
    ss_fuzz_node_init(&node, ss_fuzz_take(&in, 2), NULL, NULL);
    node.refuse_mask = ss_fuzz_take(&in, 4);
    cmd_model_t cm = {false, 0, false, 0, false, 0};
    uint32_t now = ss_fuzz_take(&in, 4); /* any start, so the 32-bit wrap is reachable */
    bool closed = false;
    while (ss_fuzz_more(&in)) {
        const uint32_t op = ss_fuzz_take(&in, 1);
        switch (op & 3u) {
        case 0:
        case 1: rx_op(&node, &cm, &in); break;
        case 2:
            now += ss_fuzz_take(&in, (op & 4u) ? 4u : 2u);
            ss_fuzz_node_poll(&node, now);
            break;
        default:
            now += ss_fuzz_take(&in, 2) * 16u;     /* up to ~1 s: whole phases */
            closed = (op & 8u) ? closed : !closed; /* bit 3: a repeated level (missing edge) */
            (void)ss_app_on_edge(&node.app, now, closed);
            ss_fuzz_node_poll(&node, now);
            break;
        }
    }
    return 0;
}
