/* SPSC edge ring on the indices of ss_spsc.h (the ordering argument is there). */
#include "ss_ring.h"

void ss_ring_init(ss_ring_t *ring)
{
    ss_spsc_init(&ring->idx);
    ring->overflow = 0;
    for (uint32_t i = 0; i < SS_RING_SIZE; i++) {
        ring->buf[i].t_us = 0;
        ring->buf[i].closed = 0;
    }
}

bool ss_ring_push(ss_ring_t *ring, uint32_t t_us, bool closed)
{
    uint32_t slot;
    if (!ss_spsc_reserve(&ring->idx, SS_RING_SIZE, &slot)) {
        ring->overflow = ring->overflow + 1u;
        return false;
    }
    ring->buf[slot].t_us = t_us;
    ring->buf[slot].closed = closed ? 1u : 0u;
    ss_spsc_publish(&ring->idx);
    return true;
}

bool ss_ring_pop(ss_ring_t *ring, ss_edge_t *out)
{
    uint32_t slot;
    if (!ss_spsc_peek(&ring->idx, SS_RING_SIZE, &slot)) {
        return false;
    }
    out->t_us = ring->buf[slot].t_us;
    out->closed = ring->buf[slot].closed;
    ss_spsc_release(&ring->idx);
    return true;
}

uint32_t ss_ring_count(const ss_ring_t *ring)
{
    return ss_spsc_count(&ring->idx);
}

uint32_t ss_ring_overflows(const ss_ring_t *ring)
{
    return ring->overflow;
}
