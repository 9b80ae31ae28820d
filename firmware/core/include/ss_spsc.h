/* Index half of a lock-free single-producer single-consumer ring, shared by the ISR-to-main-loop
 * rings (foot-switch edges in ss_ring, received CAN frames in the STM32 bxCAN driver).
 *
 * The user owns the buffer: an array of a power-of-two `size` elements, passed to every call
 * (a constant, so the masks fold). head is written only by the producer, tail only by the
 * consumer; both run free (uint32, wrapping) and are masked into the buffer, so full is
 * head - tail == size and no slot is wasted. Each side publishes its index only after a barrier
 * (ss_barrier.h): the producer after writing the slot, the consumer after reading it; the
 * consumer also orders its read of head before its read of the slot head covers.
 *
 * Producer: ss_spsc_reserve gives the buffer index to fill (false when full: the caller drops
 * the element and counts it), then ss_spsc_publish hands it over. Consumer: ss_spsc_peek gives
 * the index to read (false when empty), then ss_spsc_release hands the slot back. */
#ifndef SS_SPSC_H
#define SS_SPSC_H

#include <stdbool.h>
#include <stdint.h>

#include "ss_barrier.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    volatile uint32_t head; /* next slot to write; producer only */
    volatile uint32_t tail; /* next slot to read; consumer only */
} ss_spsc_t;

static inline void ss_spsc_init(ss_spsc_t *q)
{
    q->head = 0u;
    q->tail = 0u;
}

/* Producer: the buffer index of the next free slot in *slot; false when the ring is full. */
static inline bool ss_spsc_reserve(const ss_spsc_t *q, uint32_t size, uint32_t *slot)
{
    const uint32_t head = q->head;
    if (head - q->tail >= size) { /* unsigned: correct across index wrap */
        return false;
    }
    *slot = head & (size - 1u);
    return true;
}

/* Producer: the reserved slot is written; hand it to the consumer. */
static inline void ss_spsc_publish(ss_spsc_t *q)
{
    const uint32_t head = q->head;
    SS_MEMORY_BARRIER(); /* slot contents before the new head */
    q->head = head + 1u;
}

/* Consumer: the buffer index of the oldest element in *slot; false when the ring is empty. */
static inline bool ss_spsc_peek(const ss_spsc_t *q, uint32_t size, uint32_t *slot)
{
    const uint32_t tail = q->tail;
    if (q->head == tail) {
        return false;
    }
    SS_MEMORY_BARRIER(); /* head read before the slot it covers */
    *slot = tail & (size - 1u);
    return true;
}

/* Consumer: the peeked slot is read; hand it back to the producer. */
static inline void ss_spsc_release(ss_spsc_t *q)
{
    const uint32_t tail = q->tail;
    SS_MEMORY_BARRIER(); /* slot read before it is handed back */
    q->tail = tail + 1u;
}

/* Elements waiting (exact on the consumer side; the producer may add more meanwhile). */
static inline uint32_t ss_spsc_count(const ss_spsc_t *q)
{
    return q->head - q->tail;
}

#ifdef __cplusplus
}
#endif

#endif /* SS_SPSC_H */
