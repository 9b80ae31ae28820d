/* fault_handlers.c: the Cortex-M4 fault vectors (target only). Each finds the stacked frame
 * (MSP or PSP from EXC_RETURN bit 2) and hands it to ss_fault_entry. */
#include "fault.h"

__attribute__((section(".noinit"))) ss_fault_record_t ss_fault_noinit;

void ss_fault_entry(uint32_t *frame, uint32_t kind);

void ss_fault_entry(uint32_t *frame, uint32_t kind)
{
    ss_scb_t *scb = SS_SCB;
    if (kind == SS_FAULT_HARD &&
        ss_fault_is_semihost_bkpt(scb->HFSR, *(const volatile uint16_t *)frame[6])) {
        frame[6] += 2u;                   /* step over BKPT 0xAB */
        frame[0] = 0u;                    /* "call failed" for the semihosting caller */
        scb->HFSR = SS_SCB_HFSR_DEBUGEVT; /* write 1 to clear */
        scb->DFSR = 0x1Fu;
        return; /* exception return resumes after the BKPT */
    }
    ss_fault_capture(&ss_fault_noinit, frame, (ss_fault_kind_t)kind, scb);
    __asm volatile("dsb" ::: "memory");
    scb->AIRCR = SS_SCB_AIRCR_SYSRESET;
    __asm volatile("dsb" ::: "memory");
    for (;;) {
    }
}

#define SS_FAULT_VECTOR(name, kind)                                                                \
    __attribute__((naked)) void name(void);                                                        \
    __attribute__((naked)) void name(void)                                                         \
    {                                                                                              \
        __asm volatile("tst lr, #4\n\t"                                                            \
                       "ite eq\n\t"                                                                \
                       "mrseq r0, msp\n\t"                                                         \
                       "mrsne r0, psp\n\t"                                                         \
                       "movs r1, #" #kind "\n\t"                                                   \
                       "b ss_fault_entry\n\t");                                                    \
    }

SS_FAULT_VECTOR(HardFault_Handler, 1)
SS_FAULT_VECTOR(MemManage_Handler, 2)
SS_FAULT_VECTOR(BusFault_Handler, 3)
SS_FAULT_VECTOR(UsageFault_Handler, 4)
