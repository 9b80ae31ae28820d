/* bxcan.h: CAN1 driver for the STM32F405 bxCAN, standard 11-bit ids only.
 *
 * Bit timing at 1 Mbit/s from the 42 MHz APB1: BRP=3 gives a 71.4 ns time quantum, 14 tq per bit
 * = 1 sync + 11 (TS1) + 2 (TS2), sample point 12/14 = 85.7 %, SJW 1 tq; BTR = 0x001A0002.
 * ss_bxcan_bit_timing() computes this for any clock and rate (the HSI fallback: 16 MHz, BRP 1,
 * 16 tq, 1+13+2, 87.5 %).
 *
 * Receive: acceptance filters in 16-bit list mode (4 exact ids per bank) into FIFO0; the FIFO0
 * interrupt copies frames into a small single-producer single-consumer ring (the indices of
 * ss_spsc.h) that the main loop drains with ss_bxcan_pop(). Transmit: ss_bxcan_send() takes any
 * empty one of the three mailboxes and returns at once (false when all three are busy: the
 * application counts it as TxDropped).
 */
#ifndef SS_PORT_BXCAN_H
#define SS_PORT_BXCAN_H

#include <stdbool.h>
#include <stdint.h>

#include "ss_can.h"
#include "ss_spsc.h"
#include "stm32f405_regs.h"

#define SS_BXCAN_RX_RING 8u /* power of two */
#define SS_BXCAN_MAX_IDS 8u /* two filter banks */
_Static_assert((SS_BXCAN_RX_RING & (SS_BXCAN_RX_RING - 1u)) == 0u && SS_BXCAN_RX_RING >= 2u,
               "SS_BXCAN_RX_RING must be a power of two");

typedef struct {
    uint16_t brp; /* 1..1024 */
    uint8_t ts1;  /* 1..16 tq */
    uint8_t ts2;  /* 1..8 tq */
    uint8_t sjw;  /* 1..4 tq */
} ss_bxcan_timing_t;

enum {
    SS_BXCAN_OK = 0,
    SS_BXCAN_BAD_TIMING = 1u << 0,   /* no exact bit timing for this clock and rate */
    SS_BXCAN_INIT_TIMEOUT = 1u << 1, /* INAK did not rise after INRQ */
    SS_BXCAN_SYNC_TIMEOUT = 1u << 2, /* INAK did not fall: no 11 recessive bits (no bus?) */
    SS_BXCAN_BAD_FILTER = 1u << 3    /* more ids than SS_BXCAN_MAX_IDS, or an id above 0x7FF */
};

typedef struct {
    ss_can_t *regs;
    ss_can_frame_t ring[SS_BXCAN_RX_RING];
    ss_spsc_t rx;                 /* indices into ring, from the RX ISR to the main loop */
    volatile uint32_t rx_dropped; /* ring full or hardware FIFO overrun; RX ISR only */
    uint32_t status;              /* SS_BXCAN_* from init */
} ss_bxcan_t;

/* Exact bit timing with the sample point nearest sample_permille (pure). */
bool ss_bxcan_bit_timing(uint32_t pclk_hz, uint32_t bitrate, uint32_t sample_permille,
                         ss_bxcan_timing_t *out);
/* BTR register value for a timing (normal mode, no loopback/silent). */
uint32_t ss_bxcan_btr(const ss_bxcan_timing_t *t);
/* Filter register words for ids in 16-bit list mode: fr[2*bank] = FR1, fr[2*bank+1] = FR2; empty
 * slots repeat the first id. Returns the number of banks used, 0 when the ids do not fit. */
uint32_t ss_bxcan_filter_words(const uint16_t *ids, uint32_t n_ids, uint32_t *fr,
                               uint32_t max_banks);

/* Initialise CAN1 (clock and pins enabled by the caller). Returns and stores SS_BXCAN_* flags;
 * never blocks longer than `loops` polls per flag. */
uint32_t ss_bxcan_init(ss_bxcan_t *can, ss_can_t *regs, uint32_t pclk_hz, uint32_t bitrate,
                       const uint16_t *ids, uint32_t n_ids, uint32_t loops);

/* ss_can_send_fn: ctx is the ss_bxcan_t. Non-blocking. */
bool ss_bxcan_send(void *ctx, const ss_can_frame_t *frame);

/* FIFO0 interrupt body: moves every pending frame into the ring. */
void ss_bxcan_rx_isr(ss_bxcan_t *can);

/* Main loop: next received frame, false when none. */
bool ss_bxcan_pop(ss_bxcan_t *can, ss_can_frame_t *frame);

#endif /* SS_PORT_BXCAN_H */
