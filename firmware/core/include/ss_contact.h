/* Stride timing from foot-switch edges (docs/architecture.md).
 *
 * Edges in, strides out: at liftoff i the stride {T_f,i = t_td,i - t_lo,i-1,
 * T_s,i = t_lo,i - t_td,i} is complete. Times are a 32-bit wrapping microsecond timer; every
 * duration is an unsigned modular difference, so a wrap inside a stride is harmless (and flagged).
 *
 * Anomalies, each counted and flagged on the next stride that is emitted (flags accumulate
 * until then; the bits are PHASE_TIMING.Flags in host/protocol/slipsense.dbc):
 * - debounce: an edge that would end a phase shorter than debounce_us is a bounce: it and its
 *   partner (the edge back, within debounce_us) are dropped; one count per pair.
 * - missing edge: an edge that repeats the current state (two closes in a row, ...). The edge is
 *   taken as the start of its phase, the phase before it is unknown, so no stride is emitted until
 *   a full flight and stance are seen again.
 * - stuck switch: no edge for longer than stuck_timeout_us in flight or stance (found by
 *   ss_contact_poll, or by the late edge itself): the phase's start is dropped, so the durations
 *   across the gap are never reported.
 * - timer wrap inside the stride: reported, not an error. */
#ifndef SS_CONTACT_H
#define SS_CONTACT_H

#include <stdbool.h>
#include <stdint.h>

#include "slipsense.h" /* the codec generated from the DBC: its VAL_ tables */

#ifdef __cplusplus
extern "C" {
#endif

/* PHASE_TIMING.Flags, the values of the DBC's VAL_ table (generated in slipsense.h) */
#define SS_STRIDE_DEBOUNCE SLIPSENSE_PHASE_TIMING_FLAGS_DEBOUNCE_CHOICE     /* edge rejected */
#define SS_STRIDE_MISSING  SLIPSENSE_PHASE_TIMING_FLAGS_MISSING_EDGE_CHOICE /* resynchronised */
#define SS_STRIDE_STUCK    SLIPSENSE_PHASE_TIMING_FLAGS_STUCK_SWITCH_CHOICE /* timeout fired */
#define SS_STRIDE_WRAPPED  SLIPSENSE_PHASE_TIMING_FLAGS_TIMER_WRAP_CHOICE   /* timer wrapped */

typedef enum { SS_PHASE_UNKNOWN = 0, SS_PHASE_FLIGHT, SS_PHASE_STANCE } ss_phase_t;

typedef enum {
    SS_CONTACT_NONE = 0,  /* edge dropped (bounce, or a bounce's partner) */
    SS_CONTACT_TOUCHDOWN, /* a stance began */
    SS_CONTACT_LIFTOFF,   /* a flight began, but the stride before it is incomplete */
    SS_CONTACT_STRIDE,    /* a flight began and *stride holds the stride that just ended */
} ss_contact_event_t;

typedef struct {
    uint32_t t_flight_us; /* T_f,i */
    uint32_t t_stance_us; /* T_s,i */
    uint32_t t_td_us;     /* touchdown capture time t_td,i */
    uint32_t t_lo_us;     /* liftoff capture time t_lo,i */
    uint32_t index;       /* i: touchdowns seen since init, minus one */
    uint8_t flags;        /* SS_STRIDE_* */
} ss_stride_t;

typedef struct {
    uint32_t debounce_us;
    uint32_t stuck_timeout_us;
    ss_phase_t phase;
    uint32_t t_td_us, t_lo_us; /* last accepted touchdown / liftoff */
    bool td_valid, lo_valid;   /* false: unknown or beyond a stuck gap */
    bool partner_pending;      /* a bounce was rejected; its partner edge is expected */
    uint8_t partner_closed;
    uint32_t t_reject_us;
    bool stuck;          /* timeout fired, no edge since */
    uint8_t flags;       /* accumulated for the next stride */
    uint32_t touchdowns; /* accepted touchdowns since init */
    uint32_t strides;    /* strides emitted */
    uint32_t debounce_rejects, missing_edges, stuck_events;
} ss_contact_t;

/* debounce_us: minimum phase duration; stuck_timeout_us: longest phase, at most 2^30 (a
 * poll must come within 2^31 - stuck_timeout_us of the timeout to see it). */
void ss_contact_init(ss_contact_t *c, uint32_t debounce_us, uint32_t stuck_timeout_us);

/* Feed one edge, in capture order. SS_CONTACT_STRIDE fills *stride (else untouched). */
ss_contact_event_t ss_contact_on_edge(ss_contact_t *c, uint32_t t_us, bool closed,
                                      ss_stride_t *stride);

/* Periodic check with the current time: fires the stuck-switch timeout (counted once per gap).
 * A now_us behind the last edge (in the modular sense) is ignored. */
void ss_contact_poll(ss_contact_t *c, uint32_t now_us);

/* Edges were lost before they reached us (ring overflow): forget the phase, count n_lost missing
 * edges and flag the next stride. */
void ss_contact_resync(ss_contact_t *c, uint32_t n_lost);

/* True while a stuck-switch timeout is active (no edge since it fired). */
bool ss_contact_is_stuck(const ss_contact_t *c);

#ifdef __cplusplus
}
#endif

#endif /* SS_CONTACT_H */
