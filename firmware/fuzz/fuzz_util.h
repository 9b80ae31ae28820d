/* Shared helpers of the libFuzzer harnesses: a byte-stream reader over the fuzz input, the
 * invariant check that aborts (libFuzzer then saves the input as a crash), and an independent
 * bitwise CRC-8/SAE-J1850 (host/protocol/slipsense.dbc's check value) to judge the firmware's table one. */
#ifndef SS_FUZZ_UTIL_H
#define SS_FUZZ_UTIL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

/* A broken invariant: say which and where, then abort so libFuzzer records the input. */
#define SS_FUZZ_CHECK(cond, ...)                                                                   \
    do {                                                                                           \
        if (!(cond)) {                                                                             \
            fprintf(stderr, "fuzz invariant broken at %s:%d: %s: ", __FILE__, __LINE__, #cond);    \
            fprintf(stderr, __VA_ARGS__);                                                          \
            fputc('\n', stderr);                                                                   \
            abort();                                                                               \
        }                                                                                          \
    } while (0)

typedef struct {
    const uint8_t *p;
    size_t n, pos;
} ss_fuzz_in_t;

static inline bool ss_fuzz_more(const ss_fuzz_in_t *in)
{
    return in->pos < in->n;
}

/* Little-endian unsigned of n_bytes (1..4); bytes past the end read as zero. */
static inline uint32_t ss_fuzz_take(ss_fuzz_in_t *in, unsigned n_bytes)
{
    uint32_t v = 0;
    for (unsigned k = 0; k < n_bytes; k++) {
        const uint32_t b = in->pos < in->n ? in->p[in->pos++] : 0u;
        v |= b << (8u * k);
    }
    return v;
}

/* CRC-8/SAE-J1850 bit by bit (poly 0x1D, init 0xFF, xorout 0xFF), over the 11-bit id as two
 * little-endian bytes and data bytes 0..6, as the DBC's top comment defines the check value. */
static inline uint8_t ss_fuzz_check_value(uint32_t id, const uint8_t data[8])
{
    uint8_t bytes[9] = {(uint8_t)(id & 0xFFu), (uint8_t)((id >> 8) & 0xFFu)};
    for (unsigned k = 0; k < 7u; k++) {
        bytes[2 + k] = data[k];
    }
    uint8_t crc = 0xFFu;
    for (unsigned k = 0; k < 9u; k++) {
        crc ^= bytes[k];
        for (unsigned b = 0; b < 8u; b++) {
            crc = (crc & 0x80u) ? (uint8_t)(((unsigned)crc << 1) ^ 0x1Du)
                                : (uint8_t)((unsigned)crc << 1);
        }
    }
    return (uint8_t)(crc ^ 0xFFu);
}

#endif /* SS_FUZZ_UTIL_H */
