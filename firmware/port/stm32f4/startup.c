/* startup.c: vector table and Reset_Handler for the STM32F405 (target only).
 *
 * Reset_Handler: FPU on (CPACR CP10/CP11 full access, before any code that might touch an FP
 * register), .data copied from flash, .bss zeroed, VTOR set, fault exceptions enabled, then main().
 * .noinit (the fault record) is left alone so a record survives the reset.
 */
#include <stdint.h>

#include "stm32f405_regs.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack;
extern uint32_t _svectors;
int main(void);

void Reset_Handler(void);
void Default_Handler(void);
void SystemInit(void);

void Default_Handler(void)
{
    /* An interrupt with no handler: treat like a fault (the HardFault path records it). */
    __asm volatile("udf #0");
    for (;;) {
    }
}

#define SS_WEAK_HANDLER(name) void name(void) __attribute__((weak, alias("Default_Handler")))
SS_WEAK_HANDLER(NMI_Handler);
SS_WEAK_HANDLER(HardFault_Handler);
SS_WEAK_HANDLER(MemManage_Handler);
SS_WEAK_HANDLER(BusFault_Handler);
SS_WEAK_HANDLER(UsageFault_Handler);
SS_WEAK_HANDLER(SVC_Handler);
SS_WEAK_HANDLER(DebugMon_Handler);
SS_WEAK_HANDLER(PendSV_Handler);
SS_WEAK_HANDLER(SysTick_Handler);
SS_WEAK_HANDLER(CAN1_TX_IRQHandler);
SS_WEAK_HANDLER(CAN1_RX0_IRQHandler);
SS_WEAK_HANDLER(CAN1_SCE_IRQHandler);
SS_WEAK_HANDLER(TIM2_IRQHandler);
SS_WEAK_HANDLER(USART1_IRQHandler);

typedef void (*ss_vector_t)(void);

/* 16 system entries + SS_IRQ_COUNT device interrupts (RM0090 table 61); unused ones default. */
__attribute__((section(".isr_vector"), used)) const ss_vector_t ss_vectors[16 + SS_IRQ_COUNT] = {
    [0] = (ss_vector_t)(uintptr_t)&_estack,
    [1] = Reset_Handler,
    [2] = NMI_Handler,
    [3] = HardFault_Handler,
    [4] = MemManage_Handler,
    [5] = BusFault_Handler,
    [6] = UsageFault_Handler,
    [11] = SVC_Handler,
    [12] = DebugMon_Handler,
    [14] = PendSV_Handler,
    [15] = SysTick_Handler,
    [16 + SS_IRQ_CAN1_TX] = CAN1_TX_IRQHandler,
    [16 + SS_IRQ_CAN1_RX0] = CAN1_RX0_IRQHandler,
    [16 + SS_IRQ_CAN1_SCE] = CAN1_SCE_IRQHandler,
    [16 + SS_IRQ_TIM2] = TIM2_IRQHandler,
    [16 + SS_IRQ_USART1] = USART1_IRQHandler,
};

void SystemInit(void)
{
    SS_CPACR |= 0xFu << 20; /* CP10, CP11: full access */
    __asm volatile("dsb\n\tisb" ::: "memory");
    SS_SCB->VTOR = (uint32_t)&_svectors;
    SS_SCB->SHCSR |= SS_SCB_SHCSR_MEMFAULTENA | SS_SCB_SHCSR_BUSFAULTENA | SS_SCB_SHCSR_USGFAULTENA;
    SS_SCB->CCR |= SS_SCB_CCR_DIV0_TRP;
}

__attribute__((noreturn)) void Reset_Handler(void)
{
    SystemInit();
    /* Linker symbols: compare addresses, not pointers to (formally) different objects. */
    const uint32_t *src = &_sidata;
    for (uintptr_t a = (uintptr_t)&_sdata; a < (uintptr_t)&_edata; a += 4u) {
        *(uint32_t *)a = *src++;
    }
    for (uintptr_t a = (uintptr_t)&_sbss; a < (uintptr_t)&_ebss; a += 4u) {
        *(uint32_t *)a = 0u;
    }
    __asm volatile("" ::: "memory");
    (void)main();
    for (;;) {
        __asm volatile("wfi");
    }
}
