/* Harness (2): the contact-timing state machine, fed arbitrary edge sequences and timestamps
 * (the 32-bit wrap included), twice over: a bare ss_contact_t (the mirror) and a whole node
 * (ss_app_on_edge + ss_app_poll) on the same calls, so every stride of the mirror must come out
 * of the node as PHASE_TIMING, with nothing lost.
 *
 * Input: 2 config bytes (debounce 0..15 ms, stuck timeout, heartbeat), 4 bytes of send-refusal
 * mask, 4 bytes of start time, then ops: op & 3 == 0..2: an edge after a time step (op & 3 == 0:
 * 1 byte x 256 us, 1: 2 bytes x 16 us, 2: 4 bytes: any step, the clock may go back), closed =
 * op bit 2; op bit 3 holds the edge in the ring, else a poll follows at the edge's time;
 * op & 3 == 3: a poll after a 2-byte step x 64 us.
 *
 * Mirror checks (ss_contact.h): a stride ends at the liftoff just fed; T_s = t_lo - t_td and
 * T_f = t_td - t_lo,i-1 modulo 2^32; the stride index grows; while the clock only went forward
 * and often enough for the stuck check to see a gap (every step below 2^31 - stuck_timeout_us)
 * both durations lie in [debounce_us, stuck_timeout_us]; WRAPPED is set
 * exactly when the timer wrapped inside the stride; each of DEBOUNCE, MISSING, STUCK is set
 * exactly when its counter moved since the previous stride; counters never go back.
 * Node checks: those of fuzz_node.h; ss_app_on_edge refuses an edge only with 32 queued; until
 * the ring first overflows, each PHASE_TIMING equals the mirror's next stride (durations clamped
 * to 24 bits) and each APEX_ESTIMATE's stride bits (2, 4, 64) are exactly those of its stride
 * and of the strides sent without an estimate since the previous one; after a poll no stride
 * is left unreported. */
#include <string.h>

#include "fuzz_node.h"
#include "fuzz_util.h"

#define MAX_PENDING 32u /* SS_RING_SIZE edges, so at most 16 strides between polls */
#define TIMING_MAX  0xFFFFFFu
#define STRIDE_BITS (SS_STATUS_DEBOUNCE | SS_STATUS_MISSING | SS_STATUS_STUCK)

typedef struct {
    ss_contact_t mirror;
    ss_stride_t fifo[MAX_PENDING];
    unsigned head, count; /* mirror strides the node has not yet sent */
    bool head_estimated;
    uint8_t owed;  /* stride status bits of strides sent without an estimate */
    bool diverged; /* the node's ring overflowed: it resynchronised, the mirror did not */
    unsigned queued;
    bool forward; /* every time step so far was below 2^31 - stuck timeout: gaps are seen */
    bool have_stride;
    uint32_t last_index;
    uint32_t debounce_seen, missing_seen, stuck_seen;
} harness_t;

static uint8_t stride_bits(uint8_t flags)
{
    return (uint8_t)(((flags & SS_STRIDE_DEBOUNCE) ? SS_STATUS_DEBOUNCE : 0u) |
                     ((flags & SS_STRIDE_MISSING) ? SS_STATUS_MISSING : 0u) |
                     ((flags & SS_STRIDE_STUCK) ? SS_STATUS_STUCK : 0u));
}

static void check_counters_monotone(const harness_t *h, const ss_contact_t *before)
{
    const ss_contact_t *c = &h->mirror;
    SS_FUZZ_CHECK(c->debounce_rejects >= before->debounce_rejects &&
                      c->missing_edges >= before->missing_edges &&
                      c->stuck_events >= before->stuck_events &&
                      c->touchdowns >= before->touchdowns && c->strides >= before->strides,
                  "a contact counter went back");
}

static void check_stride(harness_t *h, const ss_stride_t *s, uint32_t t_edge)
{
    const ss_contact_t *c = &h->mirror;
    SS_FUZZ_CHECK(s->t_lo_us == t_edge, "stride ends at %u, edge at %u", (unsigned)s->t_lo_us,
                  (unsigned)t_edge);
    SS_FUZZ_CHECK(s->t_stance_us == (uint32_t)(s->t_lo_us - s->t_td_us), "T_s");
    const uint32_t t_lo_before = s->t_td_us - s->t_flight_us;
    SS_FUZZ_CHECK((s->flags & ~0x0Fu) == 0u, "flags 0x%x", s->flags);
    const bool wrapped = s->t_td_us < t_lo_before || s->t_lo_us < s->t_td_us;
    SS_FUZZ_CHECK(((s->flags & SS_STRIDE_WRAPPED) != 0u) == wrapped, "WRAPPED 0x%x, wrap %d",
                  s->flags, (int)wrapped);
    SS_FUZZ_CHECK(s->index == c->touchdowns - 1u, "index %u, touchdowns %u", (unsigned)s->index,
                  (unsigned)c->touchdowns);
    SS_FUZZ_CHECK(!h->have_stride || s->index > h->last_index, "stride index went back");
    if (h->forward) {
        const uint32_t lo = c->debounce_us, hi = c->stuck_timeout_us;
        SS_FUZZ_CHECK(s->t_flight_us >= lo && s->t_flight_us <= hi && s->t_stance_us >= lo &&
                          s->t_stance_us <= hi,
                      "T_f %u T_s %u outside [%u, %u]", (unsigned)s->t_flight_us,
                      (unsigned)s->t_stance_us, (unsigned)lo, (unsigned)hi);
    }
    SS_FUZZ_CHECK(((s->flags & SS_STRIDE_DEBOUNCE) != 0u) ==
                      (c->debounce_rejects != h->debounce_seen),
                  "DEBOUNCE flag vs counter");
    SS_FUZZ_CHECK(((s->flags & SS_STRIDE_MISSING) != 0u) == (c->missing_edges != h->missing_seen),
                  "MISSING flag vs counter");
    SS_FUZZ_CHECK(((s->flags & SS_STRIDE_STUCK) != 0u) == (c->stuck_events != h->stuck_seen),
                  "STUCK flag vs counter");
    h->debounce_seen = c->debounce_rejects;
    h->missing_seen = c->missing_edges;
    h->stuck_seen = c->stuck_events;
    h->have_stride = true;
    h->last_index = s->index;
    if (!h->diverged) {
        SS_FUZZ_CHECK(h->count < MAX_PENDING, "more strides queued than the ring holds");
        h->fifo[(h->head + h->count) % MAX_PENDING] = *s;
        h->count++;
    }
}

/* The node's frames against the mirror's strides. */
static void node_hook(ss_fuzz_node_t *n, const ss_can_frame_t *f)
{
    harness_t *h = n->hook_ctx;
    if (h->diverged) {
        return;
    }
    if (f->id == SLIPSENSE_APEX_ESTIMATE_FRAME_ID) {
        SS_FUZZ_CHECK(h->count > 0u, "an estimate without a stride");
        const ss_stride_t *s = &h->fifo[h->head];
        struct slipsense_apex_estimate_t m;
        (void)slipsense_apex_estimate_unpack(&m, f->data, f->len);
        SS_FUZZ_CHECK(m.stride == (s->index & 0xFFu), "estimate stride %u, mirror %u", m.stride,
                      (unsigned)s->index);
        const uint8_t want = (uint8_t)(h->owed | stride_bits(s->flags));
        SS_FUZZ_CHECK((m.status & STRIDE_BITS) == want, "estimate status 0x%x, stride bits 0x%x",
                      m.status, want);
        h->owed = 0;
        h->head_estimated = true;
    } else if (f->id == SLIPSENSE_PHASE_TIMING_FRAME_ID) {
        SS_FUZZ_CHECK(h->count > 0u, "PHASE_TIMING without a stride");
        const ss_stride_t *s = &h->fifo[h->head];
        struct slipsense_phase_timing_t m;
        (void)slipsense_phase_timing_unpack(&m, f->data, f->len);
        const uint32_t tf = s->t_flight_us > TIMING_MAX ? TIMING_MAX : s->t_flight_us;
        const uint32_t ts = s->t_stance_us > TIMING_MAX ? TIMING_MAX : s->t_stance_us;
        SS_FUZZ_CHECK(m.t_flight == tf && m.t_stance == ts && m.stride == (s->index & 0xFFu) &&
                          m.flags == s->flags,
                      "PHASE_TIMING %u/%u/%u/%u, mirror %u/%u/%u/%u", (unsigned)m.t_flight,
                      (unsigned)m.t_stance, m.stride, m.flags, (unsigned)tf, (unsigned)ts,
                      (unsigned)(s->index & 0xFFu), s->flags);
        if (!h->head_estimated) {
            h->owed |= stride_bits(s->flags);
        }
        h->head = (h->head + 1u) % MAX_PENDING;
        h->count--;
        h->head_estimated = false;
    }
}

static void poll(harness_t *h, ss_fuzz_node_t *node, uint32_t now)
{
    const ss_contact_t before = h->mirror;
    ss_contact_poll(&h->mirror, now);
    check_counters_monotone(h, &before);
    ss_fuzz_node_poll(node, now);
    h->queued = 0;
    SS_FUZZ_CHECK(h->diverged || h->count == 0u, "%u strides not reported after a poll", h->count);
    if (!h->diverged) {
        const ss_contact_t *a = &node->app.contact;
        SS_FUZZ_CHECK(a->debounce_rejects == h->mirror.debounce_rejects &&
                          a->missing_edges == h->mirror.missing_edges &&
                          a->stuck_events == h->mirror.stuck_events &&
                          a->strides == h->mirror.strides,
                      "node and mirror counters differ");
    }
}

static void edge(harness_t *h, ss_fuzz_node_t *node, uint32_t t, bool closed)
{
    const bool pushed = ss_app_on_edge(&node->app, t, closed);
    SS_FUZZ_CHECK(pushed == (h->queued < MAX_PENDING), "push %d with %u queued", (int)pushed,
                  h->queued);
    if (!pushed) {
        h->diverged = true;
    } else {
        h->queued++;
    }
    const ss_contact_t before = h->mirror;
    ss_stride_t s;
    memset(&s, 0, sizeof s);
    const ss_contact_event_t ev = ss_contact_on_edge(&h->mirror, t, closed, &s);
    check_counters_monotone(h, &before);
    SS_FUZZ_CHECK(ev <= SS_CONTACT_STRIDE, "event %d", (int)ev);
    SS_FUZZ_CHECK(ev != SS_CONTACT_TOUCHDOWN || closed, "touchdown on an opening edge");
    SS_FUZZ_CHECK((ev != SS_CONTACT_LIFTOFF && ev != SS_CONTACT_STRIDE) || !closed,
                  "liftoff on a closing edge");
    SS_FUZZ_CHECK((ev == SS_CONTACT_STRIDE) == (h->mirror.strides == before.strides + 1u),
                  "strides counter vs event");
    if (ev == SS_CONTACT_STRIDE) {
        check_stride(h, &s, t);
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static ss_fuzz_node_t node;
    static harness_t h;
    memset(&h, 0, sizeof h);
    h.forward = true;
    ss_fuzz_in_t in = {data, size, 0};
    ss_fuzz_node_init(&node, ss_fuzz_take(&in, 2), node_hook, &h);
    node.refuse_mask = ss_fuzz_take(&in, 4);
    ss_contact_init(&h.mirror, node.app.cfg.debounce_us, node.app.cfg.stuck_timeout_us);
    uint32_t now = ss_fuzz_take(&in, 4);
    while (ss_fuzz_more(&in)) {
        const uint32_t op = ss_fuzz_take(&in, 1);
        uint32_t step;
        switch (op & 3u) {
        case 0: step = ss_fuzz_take(&in, 1) * 256u; break;
        case 1: step = ss_fuzz_take(&in, 2) * 16u; break;
        case 2: step = ss_fuzz_take(&in, 4); break;
        default: step = ss_fuzz_take(&in, 2) * 64u; break;
        }
        h.forward = h.forward && step < 0x80000000u - node.app.cfg.stuck_timeout_us;
        now += step;
        if ((op & 3u) == 3u) {
            poll(&h, &node, now);
            continue;
        }
        edge(&h, &node, now, (op & 4u) != 0u);
        if ((op & 8u) == 0u) {
            poll(&h, &node, now);
        }
    }
    return 0;
}
