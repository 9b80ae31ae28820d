/* Stride state machine; the rules are in ss_contact.h. */
#include "ss_contact.h"

#include <string.h>

/* Modular elapsed time a - b; values of 2^31 or more mean "b is after a" (stale clock). */
static inline uint32_t elapsed(uint32_t a, uint32_t b)
{
    return a - b;
}

static inline bool in_past(uint32_t dt)
{
    return dt >= 0x80000000u;
}

void ss_contact_init(ss_contact_t *c, uint32_t debounce_us, uint32_t stuck_timeout_us)
{
    memset(c, 0, sizeof *c);
    c->debounce_us = debounce_us;
    c->stuck_timeout_us = stuck_timeout_us;
    c->phase = SS_PHASE_UNKNOWN;
}

/* Start of the current phase, if known. */
static bool phase_start(const ss_contact_t *c, uint32_t *t)
{
    if (c->phase == SS_PHASE_STANCE && c->td_valid) {
        *t = c->t_td_us;
        return true;
    }
    if (c->phase == SS_PHASE_FLIGHT && c->lo_valid) {
        *t = c->t_lo_us;
        return true;
    }
    return false;
}

static void fire_stuck(ss_contact_t *c)
{
    c->stuck = true;
    c->stuck_events++;
    c->flags |= SS_STRIDE_STUCK;
    /* the phase's start is too old to measure from */
    if (c->phase == SS_PHASE_STANCE) {
        c->td_valid = false;
    } else {
        c->lo_valid = false;
    }
}

static void check_stuck(ss_contact_t *c, uint32_t now_us)
{
    uint32_t t0;
    if (c->stuck || !phase_start(c, &t0)) {
        return;
    }
    const uint32_t dt = elapsed(now_us, t0);
    if (!in_past(dt) && dt > c->stuck_timeout_us) {
        fire_stuck(c);
    }
}

static void missing_edge(ss_contact_t *c)
{
    c->missing_edges++;
    c->flags |= SS_STRIDE_MISSING;
}

static ss_contact_event_t touchdown(ss_contact_t *c, uint32_t t_us)
{
    c->phase = SS_PHASE_STANCE;
    c->t_td_us = t_us;
    c->td_valid = true;
    c->touchdowns++;
    return SS_CONTACT_TOUCHDOWN;
}

static ss_contact_event_t liftoff(ss_contact_t *c, uint32_t t_us, ss_stride_t *stride)
{
    ss_contact_event_t ev = SS_CONTACT_LIFTOFF;
    if (c->phase == SS_PHASE_STANCE && c->td_valid && c->lo_valid) {
        stride->t_flight_us = elapsed(c->t_td_us, c->t_lo_us);
        stride->t_stance_us = elapsed(t_us, c->t_td_us);
        stride->t_td_us = c->t_td_us;
        stride->t_lo_us = t_us;
        stride->index = c->touchdowns - 1u;
        if (c->t_td_us < c->t_lo_us || t_us < c->t_td_us) {
            c->flags |= SS_STRIDE_WRAPPED;
        }
        stride->flags = c->flags;
        c->flags = 0;
        c->strides++;
        ev = SS_CONTACT_STRIDE;
    }
    c->phase = SS_PHASE_FLIGHT;
    c->t_lo_us = t_us;
    c->lo_valid = true;
    return ev;
}

ss_contact_event_t ss_contact_on_edge(ss_contact_t *c, uint32_t t_us, bool closed,
                                      ss_stride_t *stride)
{
    const uint8_t level = closed ? 1u : 0u;

    if (c->partner_pending) {
        c->partner_pending = false;
        if (level == c->partner_closed) {
            if (elapsed(t_us, c->t_reject_us) < c->debounce_us) {
                return SS_CONTACT_NONE; /* the bounce's way back: already counted */
            }
        } else {
            missing_edge(c); /* the rejected edge repeated: the edge between was lost */
        }
    }

    check_stuck(c, t_us); /* a late edge proves the gap even if nobody polled */

    const bool ends_phase =
        (c->phase == SS_PHASE_STANCE && !closed) || (c->phase == SS_PHASE_FLIGHT && closed);
    const bool repeats_phase =
        (c->phase == SS_PHASE_STANCE && closed) || (c->phase == SS_PHASE_FLIGHT && !closed);
    uint32_t t0;
    if (ends_phase && phase_start(c, &t0) && elapsed(t_us, t0) < c->debounce_us) {
        c->debounce_rejects++;
        c->flags |= SS_STRIDE_DEBOUNCE;
        c->partner_pending = true;
        c->partner_closed = c->phase == SS_PHASE_STANCE ? 1u : 0u;
        c->t_reject_us = t_us;
        return SS_CONTACT_NONE;
    }
    c->stuck = false;
    if (repeats_phase) {
        missing_edge(c);
        if (closed) {
            c->lo_valid = false; /* the flight before this touchdown is unknown */
        } else {
            c->td_valid = false; /* so is the stance before this liftoff */
        }
    }
    return closed ? touchdown(c, t_us) : liftoff(c, t_us, stride);
}

void ss_contact_poll(ss_contact_t *c, uint32_t now_us)
{
    check_stuck(c, now_us);
}

void ss_contact_resync(ss_contact_t *c, uint32_t n_lost)
{
    c->phase = SS_PHASE_UNKNOWN;
    c->td_valid = false;
    c->lo_valid = false;
    c->partner_pending = false;
    c->missing_edges += n_lost;
    c->flags |= SS_STRIDE_MISSING;
}

bool ss_contact_is_stuck(const ss_contact_t *c)
{
    return c->stuck;
}
