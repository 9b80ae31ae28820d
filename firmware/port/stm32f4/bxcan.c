/* bxcan.c: see bxcan.h. */
#include "bxcan.h"

static bool wait_bits(volatile uint32_t *reg, uint32_t mask, uint32_t want, uint32_t loops)
{
    for (uint32_t i = 0; i < loops; i++) {
        if ((*reg & mask) == want) {
            return true;
        }
    }
    return false;
}

bool ss_bxcan_bit_timing(uint32_t pclk_hz, uint32_t bitrate, uint32_t sample_permille,
                         ss_bxcan_timing_t *out)
{
    bool found = false;
    uint32_t best_err = UINT32_MAX;
    if (bitrate == 0u) {
        return false;
    }
    /* Most time quanta per bit first (finest resync), 8..25 tq as the bxCAN allows. */
    for (uint32_t tq = 25u; tq >= 8u; tq--) {
        if (pclk_hz % (bitrate * tq) != 0u) {
            continue;
        }
        uint32_t brp = pclk_hz / (bitrate * tq);
        if (brp < 1u || brp > 1024u) {
            continue;
        }
        for (uint32_t ts2 = 1u; ts2 <= 8u; ts2++) {
            uint32_t ts1 = tq - 1u - ts2;
            if (ts1 < 1u || ts1 > 16u) {
                continue;
            }
            uint32_t sp = 1000u * (1u + ts1) / tq;
            uint32_t err = sp > sample_permille ? sp - sample_permille : sample_permille - sp;
            if (err < best_err) {
                best_err = err;
                out->brp = (uint16_t)brp;
                out->ts1 = (uint8_t)ts1;
                out->ts2 = (uint8_t)ts2;
                out->sjw = 1u;
                found = true;
            }
        }
    }
    return found;
}

uint32_t ss_bxcan_btr(const ss_bxcan_timing_t *t)
{
    return (uint32_t)(t->sjw - 1u) << 24 | (uint32_t)(t->ts2 - 1u) << 20 |
           (uint32_t)(t->ts1 - 1u) << 16 | (uint32_t)(t->brp - 1u);
}

uint32_t ss_bxcan_filter_words(const uint16_t *ids, uint32_t n_ids, uint32_t *fr,
                               uint32_t max_banks)
{
    uint32_t banks = (n_ids + 3u) / 4u;
    if (n_ids == 0u || banks > max_banks) {
        return 0u;
    }
    for (uint32_t b = 0u; b < banks; b++) {
        uint32_t slot[4];
        for (uint32_t k = 0u; k < 4u; k++) {
            uint32_t i = 4u * b + k;
            uint16_t id = i < n_ids ? ids[i] : ids[0];
            if (id > 0x7FFu) {
                return 0u;
            }
            slot[k] = (uint32_t)id << 5; /* STID[15:5], RTR=0, IDE=0 */
        }
        fr[2u * b] = slot[0] | slot[1] << 16;
        fr[2u * b + 1u] = slot[2] | slot[3] << 16;
    }
    return banks;
}

uint32_t ss_bxcan_init(ss_bxcan_t *can, ss_can_t *regs, uint32_t pclk_hz, uint32_t bitrate,
                       const uint16_t *ids, uint32_t n_ids, uint32_t loops)
{
    ss_bxcan_timing_t t;
    uint32_t fr[2u * (SS_BXCAN_MAX_IDS / 4u)];
    can->regs = regs;
    ss_spsc_init(&can->rx);
    can->rx_dropped = 0u;
    can->status = SS_BXCAN_OK;
    if (!ss_bxcan_bit_timing(pclk_hz, bitrate, 875u, &t)) {
        can->status |= SS_BXCAN_BAD_TIMING;
        return can->status;
    }
    uint32_t banks = ss_bxcan_filter_words(ids, n_ids, fr, SS_BXCAN_MAX_IDS / 4u);
    if (banks == 0u) {
        can->status |= SS_BXCAN_BAD_FILTER;
        return can->status;
    }
    regs->MCR = (regs->MCR & ~SS_CAN_MCR_SLEEP) | SS_CAN_MCR_INRQ;
    if (!wait_bits(&regs->MSR, SS_CAN_MSR_INAK, SS_CAN_MSR_INAK, loops)) {
        can->status |= SS_BXCAN_INIT_TIMEOUT;
        return can->status;
    }
    regs->MCR = SS_CAN_MCR_INRQ | SS_CAN_MCR_ABOM | SS_CAN_MCR_TXFP;
    regs->BTR = ss_bxcan_btr(&t);

    regs->FMR = SS_CAN_FMR_FINIT | 14u << SS_CAN_FMR_CAN2SB_POS; /* banks 0..13 for CAN1 */
    uint32_t mask = (1u << banks) - 1u;
    regs->FA1R &= ~mask;
    regs->FM1R |= mask;   /* list mode */
    regs->FS1R &= ~mask;  /* dual 16-bit */
    regs->FFA1R &= ~mask; /* FIFO0 */
    for (uint32_t b = 0u; b < banks; b++) {
        regs->FB[b].FR1 = fr[2u * b];
        regs->FB[b].FR2 = fr[2u * b + 1u];
    }
    regs->FA1R |= mask;
    regs->FMR &= ~SS_CAN_FMR_FINIT;

    regs->IER = SS_CAN_IER_FMPIE0 | SS_CAN_IER_FOVIE0;
    regs->MCR &= ~SS_CAN_MCR_INRQ;
    if (!wait_bits(&regs->MSR, SS_CAN_MSR_INAK, 0u, loops)) {
        /* Not fatal: the controller joins the bus by itself once it sees 11 recessive bits. */
        can->status |= SS_BXCAN_SYNC_TIMEOUT;
    }
    return can->status;
}

bool ss_bxcan_send(void *ctx, const ss_can_frame_t *frame)
{
    ss_bxcan_t *can = ctx;
    ss_can_t *regs = can->regs;
    uint32_t tsr = regs->TSR;
    uint32_t box;
    if ((tsr & (7u << 26)) == 0u || frame->id > 0x7FFu || frame->len > 8u) {
        return false;
    }
    box = (tsr >> SS_CAN_TSR_CODE_POS) & 3u; /* CODE: an empty mailbox when any is empty */
    if (box > 2u || (tsr & (SS_CAN_TSR_TME0 << box)) == 0u) {
        return false;
    }
    uint32_t lo = 0u, hi = 0u;
    for (uint32_t i = 0u; i < frame->len; i++) {
        if (i < 4u) {
            lo |= (uint32_t)frame->data[i] << (8u * i);
        } else {
            hi |= (uint32_t)frame->data[i] << (8u * (i - 4u));
        }
    }
    regs->TX[box].TDTR = frame->len;
    regs->TX[box].TDLR = lo;
    regs->TX[box].TDHR = hi;
    regs->TX[box].TIR = frame->id << SS_CAN_TIR_STID_POS | SS_CAN_TIR_TXRQ;
    return true;
}

/* A standard data frame from FIFO0's mailbox words; DLC above 8 is clamped to 8. */
static void decode_rx_frame(ss_can_frame_t *f, uint32_t rir, uint32_t rdtr, uint32_t lo,
                            uint32_t hi)
{
    f->id = rir >> SS_CAN_TIR_STID_POS;
    f->len = (uint8_t)((rdtr & 0xFu) > 8u ? 8u : (rdtr & 0xFu));
    for (uint32_t i = 0u; i < 4u; i++) {
        f->data[i] = (uint8_t)(lo >> (8u * i));
        f->data[4u + i] = (uint8_t)(hi >> (8u * i));
    }
}

void ss_bxcan_rx_isr(ss_bxcan_t *can)
{
    ss_can_t *regs = can->regs;
    if (regs->RF0R & SS_CAN_RF0R_FOVR0) {
        can->rx_dropped++;
        regs->RF0R = SS_CAN_RF0R_FOVR0; /* rc_w1 */
    }
    /* Bounded: the FIFO holds at most 3 frames. */
    for (uint32_t n = 0u; n < 3u && (regs->RF0R & SS_CAN_RF0R_FMP0_MASK) != 0u; n++) {
        uint32_t rir = regs->RX[0].RIR;
        uint32_t rdtr = regs->RX[0].RDTR;
        uint32_t lo = regs->RX[0].RDLR;
        uint32_t hi = regs->RX[0].RDHR;
        regs->RF0R = SS_CAN_RF0R_RFOM0; /* release the FIFO slot */
        if (rir & (SS_CAN_RIR_IDE | SS_CAN_RIR_RTR)) {
            continue; /* the filters pass only standard data frames; be safe anyway */
        }
        uint32_t slot;
        if (!ss_spsc_reserve(&can->rx, SS_BXCAN_RX_RING, &slot)) {
            can->rx_dropped++;
            continue;
        }
        decode_rx_frame(&can->ring[slot], rir, rdtr, lo, hi);
        ss_spsc_publish(&can->rx);
    }
}

bool ss_bxcan_pop(ss_bxcan_t *can, ss_can_frame_t *frame)
{
    uint32_t slot;
    if (!ss_spsc_peek(&can->rx, SS_BXCAN_RX_RING, &slot)) {
        return false;
    }
    *frame = can->ring[slot];
    ss_spsc_release(&can->rx);
    return true;
}
