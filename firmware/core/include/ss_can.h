/* A classic CAN frame and the send function every port provides: the one type the core, the
 * STM32 bxCAN driver and the POSIX bus share. */
#ifndef SS_CAN_H
#define SS_CAN_H

#include <stdbool.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef struct {
    uint32_t id; /* 11-bit standard identifier */
    uint8_t len;
    uint8_t data[8];
} ss_can_frame_t;

/* Non-blocking send: false when no mailbox is free (the frame is dropped, counted in TxDropped). */
typedef bool (*ss_can_send_fn)(void *ctx, const ss_can_frame_t *frame);

#ifdef __cplusplus
}
#endif

#endif /* SS_CAN_H */
