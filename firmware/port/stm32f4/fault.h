/* fault.h: fault records that survive a reset.
 *
 * HardFault, MemManage, BusFault and UsageFault store the fault status registers and the stacked
 * PC/LR/xPSR in a .noinit RAM record (not cleared by the startup code), then reset the chip.
 * The next boot takes the record (ss_fault_take) and reports it on USART1 and semihosting. A magic
 * and a checksum tell a record from the random contents of RAM after power-up.
 */
#ifndef SS_PORT_FAULT_H
#define SS_PORT_FAULT_H

#include <stdbool.h>
#include <stdint.h>

#include "stm32f405_regs.h"

#define SS_FAULT_MAGIC 0x5AFE1F00u

typedef enum {
    SS_FAULT_HARD = 1,
    SS_FAULT_MEMMANAGE = 2,
    SS_FAULT_BUS = 3,
    SS_FAULT_USAGE = 4
} ss_fault_kind_t;

typedef struct {
    uint32_t magic;
    uint32_t kind; /* ss_fault_kind_t */
    uint32_t cfsr, hfsr, mmfar, bfar;
    uint32_t pc, lr, xpsr; /* from the exception stack frame */
    uint32_t check;        /* xor of the words above and ~magic */
} ss_fault_record_t;

/* Fill *rec from the stacked frame (r0 r1 r2 r3 r12 lr pc xpsr) and the SCB (pure apart from the
 * register reads, so host tests pass fake blocks). */
void ss_fault_capture(ss_fault_record_t *rec, const uint32_t frame[8], ss_fault_kind_t kind,
                      const ss_scb_t *scb);

/* Copy a valid record to *out and invalidate it; false when there is none. */
bool ss_fault_take(ss_fault_record_t *rec, ss_fault_record_t *out);

/* "fault: bus pc=0x... lr=0x... cfsr=0x... hfsr=0x... bfar=0x..." */
void ss_fault_describe(const ss_fault_record_t *rec, char *buf, uint32_t len);

/* A HardFault that is only a semihosting BKPT 0xAB with no debugger attached (DEBUGEVT set and
 * the halfword at PC is 0xBEAB): the handler skips it instead of resetting, so the image that
 * prints over semihosting in QEMU runs on a board without a probe. */
bool ss_fault_is_semihost_bkpt(uint32_t hfsr, uint16_t insn_at_pc);

/* The record itself, in .noinit (target build). */
extern ss_fault_record_t ss_fault_noinit;

#endif /* SS_PORT_FAULT_H */
