/* SPSC edge ring; the ordering argument is in ss_ring.h. */
#include "ss_ring.h"

#include "ss_barrier.h"

#define SS_RING_MASK (SS_RING_SIZE - 1u)

void ss_ring_init(ss_ring_t *ring)
{
    ring->head = 0;
    ring->tail = 0;
    ring->overflow = 0;
    for (uint32_t i = 0; i < SS_RING_SIZE; i++) {
        ring->buf[i].t_us = 0;
        ring->buf[i].closed = 0;
    }
}

bool ss_ring_push(ss_ring_t *ring, uint32_t t_us, bool closed)
{
    const uint32_t head = ring->head;
    if (head - ring->tail >= SS_RING_SIZE) { /* unsigned: correct across index wrap */
        ring->overflow = ring->overflow + 1u;
        return false;
    }
    ring->buf[head & SS_RING_MASK].t_us = t_us;
    ring->buf[head & SS_RING_MASK].closed = closed ? 1u : 0u;
    SS_MEMORY_BARRIER(); /* slot contents before the new head */
    ring->head = head + 1u;
    return true;
}

bool ss_ring_pop(ss_ring_t *ring, ss_edge_t *out)
{
    const uint32_t tail = ring->tail;
    if (ring->head == tail) {
        return false;
    }
    SS_MEMORY_BARRIER(); /* head read before the slot it covers */
    out->t_us = ring->buf[tail & SS_RING_MASK].t_us;
    out->closed = ring->buf[tail & SS_RING_MASK].closed;
    SS_MEMORY_BARRIER(); /* slot read before it is handed back */
    ring->tail = tail + 1u;
    return true;
}

uint32_t ss_ring_count(const ss_ring_t *ring)
{
    return ring->head - ring->tail;
}

uint32_t ss_ring_overflows(const ss_ring_t *ring)
{
    return ring->overflow;
}
