/* Lock-free single-producer single-consumer ring of foot-switch edges.
 *
 * The producer (the input-capture ISR) calls ss_ring_push with the hardware capture time; the
 * consumer (the main loop) calls ss_ring_pop. The indices and their memory ordering are the
 * shared SPSC piece of ss_spsc.h. A push into a full ring drops the new edge and counts it (the
 * contact state machine then resynchronises). */
#ifndef SS_RING_H
#define SS_RING_H

#include <stdbool.h>
#include <stdint.h>

#include "ss_spsc.h"

#ifdef __cplusplus
extern "C" {
#endif

#ifndef SS_RING_SIZE
#define SS_RING_SIZE 32u /* edges; a stride is 2, so 16 strides of slack for a busy main loop */
#endif
_Static_assert((SS_RING_SIZE & (SS_RING_SIZE - 1u)) == 0u && SS_RING_SIZE >= 2u,
               "SS_RING_SIZE must be a power of two");

typedef struct {
    uint32_t t_us;  /* capture timestamp, 1 MHz 32-bit wrapping timer */
    uint8_t closed; /* 1: switch closed (touchdown edge), 0: opened (liftoff edge) */
} ss_edge_t;

typedef struct {
    ss_spsc_t idx;              /* head and tail into buf */
    volatile uint32_t overflow; /* edges dropped because the ring was full; producer only */
    ss_edge_t buf[SS_RING_SIZE];
} ss_ring_t;

void ss_ring_init(ss_ring_t *ring);

/* Producer side (ISR safe, never blocks). false: ring full, the edge was dropped and counted. */
bool ss_ring_push(ss_ring_t *ring, uint32_t t_us, bool closed);

/* Consumer side. false: ring empty, *out untouched. */
bool ss_ring_pop(ss_ring_t *ring, ss_edge_t *out);

/* Edges waiting (consumer side view). */
uint32_t ss_ring_count(const ss_ring_t *ring);

/* Edges dropped since init (wraps modulo 2^32). */
uint32_t ss_ring_overflows(const ss_ring_t *ring);

#ifdef __cplusplus
}
#endif

#endif /* SS_RING_H */
