/* stm32f405_regs.h: the one place where the STM32F405 registers this port uses are defined.
 *
 * Addresses and bit positions from RM0090 rev 19 (STM32F405/415/407/417 reference manual) and the
 * Cortex-M4 generic user guide (SCB, NVIC, CPACR). Only the peripherals the firmware touches are
 * here. Each block is a struct of volatile words laid out exactly like the hardware, so a driver
 * takes a pointer to its block: on the target the real address, in host tests a fake block in RAM.
 */
#ifndef SS_STM32F405_REGS_H
#define SS_STM32F405_REGS_H

#include <stddef.h>
#include <stdint.h>

#define SS_REG volatile uint32_t

/* ---- RCC (RM0090 7.3, base 0x4002 3800) ---- */
typedef struct {
    SS_REG CR;        /* 0x00 */
    SS_REG PLLCFGR;   /* 0x04 */
    SS_REG CFGR;      /* 0x08 */
    SS_REG CIR;       /* 0x0C */
    SS_REG AHB1RSTR;  /* 0x10 */
    SS_REG AHB2RSTR;  /* 0x14 */
    SS_REG AHB3RSTR;  /* 0x18 */
    SS_REG RESERVED0; /* 0x1C */
    SS_REG APB1RSTR;  /* 0x20 */
    SS_REG APB2RSTR;  /* 0x24 */
    SS_REG RESERVED1[2];
    SS_REG AHB1ENR; /* 0x30 */
    SS_REG AHB2ENR; /* 0x34 */
    SS_REG AHB3ENR; /* 0x38 */
    SS_REG RESERVED2;
    SS_REG APB1ENR; /* 0x40 */
    SS_REG APB2ENR; /* 0x44 */
    SS_REG RESERVED3[2];
    SS_REG AHB1LPENR; /* 0x50 */
    SS_REG AHB2LPENR; /* 0x54 */
    SS_REG AHB3LPENR; /* 0x58 */
    SS_REG RESERVED4;
    SS_REG APB1LPENR; /* 0x60 */
    SS_REG APB2LPENR; /* 0x64 */
    SS_REG RESERVED5[2];
    SS_REG BDCR; /* 0x70 */
    SS_REG CSR;  /* 0x74 */
    SS_REG RESERVED6[2];
    SS_REG SSCGR;      /* 0x80 */
    SS_REG PLLI2SCFGR; /* 0x84 */
} ss_rcc_t;

#define SS_RCC_CR_HSION         (1u << 0)
#define SS_RCC_CR_HSIRDY        (1u << 1)
#define SS_RCC_CR_HSEON         (1u << 16)
#define SS_RCC_CR_HSERDY        (1u << 17)
#define SS_RCC_CR_HSEBYP        (1u << 18)
#define SS_RCC_CR_PLLON         (1u << 24)
#define SS_RCC_CR_PLLRDY        (1u << 25)
#define SS_RCC_PLLCFGR_M_POS    0u  /* PLLM[5:0]  2..63 */
#define SS_RCC_PLLCFGR_N_POS    6u  /* PLLN[14:6] 50..432 */
#define SS_RCC_PLLCFGR_P_POS    16u /* PLLP[17:16] 0:/2 1:/4 2:/6 3:/8 */
#define SS_RCC_PLLCFGR_SRC_HSE  (1u << 22)
#define SS_RCC_PLLCFGR_Q_POS    24u /* PLLQ[27:24] 2..15 */
#define SS_RCC_CFGR_SW_MASK     (3u << 0)
#define SS_RCC_CFGR_SW_HSI      (0u << 0)
#define SS_RCC_CFGR_SW_PLL      (2u << 0)
#define SS_RCC_CFGR_SWS_MASK    (3u << 2)
#define SS_RCC_CFGR_SWS_HSI     (0u << 2)
#define SS_RCC_CFGR_SWS_PLL     (2u << 2)
#define SS_RCC_CFGR_HPRE_POS    4u  /* 0xxx: /1 */
#define SS_RCC_CFGR_PPRE1_POS   10u /* 0xx: /1, 100: /2, 101: /4, 110: /8, 111: /16 */
#define SS_RCC_CFGR_PPRE2_POS   13u
#define SS_RCC_CFGR_PRE_MASK    7u
#define SS_RCC_AHB1ENR_GPIOAEN  (1u << 0)
#define SS_RCC_AHB1ENR_GPIOBEN  (1u << 1)
#define SS_RCC_AHB1ENR_CCMEN    (1u << 20)
#define SS_RCC_APB1ENR_TIM2EN   (1u << 0)
#define SS_RCC_APB1ENR_CAN1EN   (1u << 25)
#define SS_RCC_APB2ENR_USART1EN (1u << 4)
#define SS_RCC_CSR_RMVF         (1u << 24)
#define SS_RCC_CSR_BORRSTF      (1u << 25)
#define SS_RCC_CSR_PINRSTF      (1u << 26)
#define SS_RCC_CSR_PORRSTF      (1u << 27)
#define SS_RCC_CSR_SFTRSTF      (1u << 28)
#define SS_RCC_CSR_IWDGRSTF     (1u << 29)
#define SS_RCC_CSR_WWDGRSTF     (1u << 30)

/* ---- Flash interface (RM0090 3.9, base 0x4002 3C00) ---- */
typedef struct {
    SS_REG ACR;     /* 0x00 */
    SS_REG KEYR;    /* 0x04 */
    SS_REG OPTKEYR; /* 0x08 */
    SS_REG SR;      /* 0x0C */
    SS_REG CR;      /* 0x10 */
    SS_REG OPTCR;   /* 0x14 */
} ss_flash_t;

#define SS_FLASH_ACR_LATENCY_MASK 0xFu
#define SS_FLASH_ACR_PRFTEN       (1u << 8)
#define SS_FLASH_ACR_ICEN         (1u << 9)
#define SS_FLASH_ACR_DCEN         (1u << 10)

/* ---- GPIO (RM0090 8.4, GPIOA 0x4002 0000, GPIOB 0x4002 0400) ---- */
typedef struct {
    SS_REG MODER;   /* 0x00 2 bits/pin: 00 in, 01 out, 10 AF, 11 analog */
    SS_REG OTYPER;  /* 0x04 */
    SS_REG OSPEEDR; /* 0x08 */
    SS_REG PUPDR;   /* 0x0C 2 bits/pin: 01 pull-up */
    SS_REG IDR;     /* 0x10 */
    SS_REG ODR;     /* 0x14 */
    SS_REG BSRR;    /* 0x18 */
    SS_REG LCKR;    /* 0x1C */
    SS_REG AFR[2];  /* 0x20 AFRL (pins 0..7), 0x24 AFRH (pins 8..15), 4 bits/pin */
} ss_gpio_t;

/* ---- General-purpose timer TIM2 (RM0090 18.4, base 0x4000 0000, 32-bit) ---- */
typedef struct {
    SS_REG CR1;   /* 0x00 */
    SS_REG CR2;   /* 0x04 */
    SS_REG SMCR;  /* 0x08 */
    SS_REG DIER;  /* 0x0C */
    SS_REG SR;    /* 0x10 rc_w0: write 0 to clear a flag, 1 leaves it */
    SS_REG EGR;   /* 0x14 */
    SS_REG CCMR1; /* 0x18 */
    SS_REG CCMR2; /* 0x1C */
    SS_REG CCER;  /* 0x20 */
    SS_REG CNT;   /* 0x24 */
    SS_REG PSC;   /* 0x28 */
    SS_REG ARR;   /* 0x2C */
    SS_REG RESERVED0;
    SS_REG CCR1; /* 0x34 */
    SS_REG CCR2; /* 0x38 */
    SS_REG CCR3; /* 0x3C */
    SS_REG CCR4; /* 0x40 */
    SS_REG RESERVED1;
    SS_REG DCR;  /* 0x48 */
    SS_REG DMAR; /* 0x4C */
    SS_REG OR;   /* 0x50 */
} ss_tim_t;

#define SS_TIM_CR1_CEN        (1u << 0)
#define SS_TIM_EGR_UG         (1u << 0)
#define SS_TIM_DIER_CC1IE     (1u << 1)
#define SS_TIM_DIER_CC2IE     (1u << 2)
#define SS_TIM_SR_CC1IF       (1u << 1)
#define SS_TIM_SR_CC2IF       (1u << 2)
#define SS_TIM_SR_CC1OF       (1u << 9)
#define SS_TIM_CCMR1_CC1S_TI1 (1u << 0) /* CC1 is an input, IC1 on TI1 */
#define SS_TIM_CCMR1_IC1F_POS 4u        /* IC1F[7:4] input filter */
#define SS_TIM_CCER_CC1E      (1u << 0)
#define SS_TIM_CCER_CC1P      (1u << 1)
#define SS_TIM_CCER_CC1NP     (1u << 3) /* CC1P=CC1NP=1: both edges */

/* ---- bxCAN (RM0090 32.9, CAN1 base 0x4000 6400) ---- */
typedef struct {
    SS_REG TIR;  /* identifier: STID[31:21], EXID[20:3], IDE 2, RTR 1, TXRQ 0 */
    SS_REG TDTR; /* DLC[3:0] */
    SS_REG TDLR; /* data bytes 0..3, byte 0 in bits 7:0 */
    SS_REG TDHR; /* data bytes 4..7 */
} ss_can_mailbox_t;

typedef struct {
    SS_REG RIR;  /* identifier: STID[31:21], IDE 2, RTR 1 */
    SS_REG RDTR; /* DLC[3:0], FMI[15:8], TIME[31:16] */
    SS_REG RDLR;
    SS_REG RDHR;
} ss_can_rx_mailbox_t;

typedef struct {
    SS_REG FR1;
    SS_REG FR2;
} ss_can_filter_bank_t;

typedef struct {
    SS_REG MCR;                /* 0x000 */
    SS_REG MSR;                /* 0x004 */
    SS_REG TSR;                /* 0x008 */
    SS_REG RF0R;               /* 0x00C */
    SS_REG RF1R;               /* 0x010 */
    SS_REG IER;                /* 0x014 */
    SS_REG ESR;                /* 0x018 */
    SS_REG BTR;                /* 0x01C */
    SS_REG RESERVED0[88];      /* 0x020 .. 0x17F */
    ss_can_mailbox_t TX[3];    /* 0x180 */
    ss_can_rx_mailbox_t RX[2]; /* 0x1B0 FIFO0, 0x1C0 FIFO1 */
    SS_REG RESERVED1[12];      /* 0x1D0 .. 0x1FF */
    SS_REG FMR;                /* 0x200 */
    SS_REG FM1R;               /* 0x204 1: list mode */
    SS_REG RESERVED2;
    SS_REG FS1R; /* 0x20C 1: single 32-bit, 0: dual 16-bit */
    SS_REG RESERVED3;
    SS_REG FFA1R; /* 0x214 0: FIFO0 */
    SS_REG RESERVED4;
    SS_REG FA1R;                 /* 0x21C 1: bank active */
    SS_REG RESERVED5[8];         /* 0x220 .. 0x23F */
    ss_can_filter_bank_t FB[28]; /* 0x240 */
} ss_can_t;

#define SS_CAN_MCR_INRQ       (1u << 0)
#define SS_CAN_MCR_SLEEP      (1u << 1)
#define SS_CAN_MCR_TXFP       (1u << 2) /* transmit in request order, not by id */
#define SS_CAN_MCR_NART       (1u << 4)
#define SS_CAN_MCR_AWUM       (1u << 5)
#define SS_CAN_MCR_ABOM       (1u << 6) /* automatic bus-off recovery */
#define SS_CAN_MSR_INAK       (1u << 0)
#define SS_CAN_MSR_SLAK       (1u << 1)
#define SS_CAN_TSR_TME0       (1u << 26)
#define SS_CAN_TSR_CODE_POS   24u
#define SS_CAN_RF0R_FMP0_MASK 3u
#define SS_CAN_RF0R_FULL0     (1u << 3)
#define SS_CAN_RF0R_FOVR0     (1u << 4)
#define SS_CAN_RF0R_RFOM0     (1u << 5)
#define SS_CAN_IER_FMPIE0     (1u << 1)
#define SS_CAN_IER_FOVIE0     (1u << 3)
#define SS_CAN_TIR_TXRQ       (1u << 0)
#define SS_CAN_TIR_IDE        (1u << 2)
#define SS_CAN_TIR_STID_POS   21u
#define SS_CAN_RIR_RTR        (1u << 1)
#define SS_CAN_RIR_IDE        (1u << 2)
#define SS_CAN_FMR_FINIT      (1u << 0)
#define SS_CAN_FMR_CAN2SB_POS 8u

/* ---- USART1 (RM0090 30.6, base 0x4001 1000) ---- */
typedef struct {
    SS_REG SR;   /* 0x00 */
    SS_REG DR;   /* 0x04 */
    SS_REG BRR;  /* 0x08 */
    SS_REG CR1;  /* 0x0C */
    SS_REG CR2;  /* 0x10 */
    SS_REG CR3;  /* 0x14 */
    SS_REG GTPR; /* 0x18 */
} ss_usart_t;

#define SS_USART_SR_TXE (1u << 7)
#define SS_USART_CR1_TE (1u << 3)
#define SS_USART_CR1_UE (1u << 13)

/* ---- Independent watchdog (RM0090 21.4, base 0x4000 3000) ---- */
typedef struct {
    SS_REG KR;  /* 0x00 0xCCCC start, 0x5555 unlock PR/RLR, 0xAAAA reload */
    SS_REG PR;  /* 0x04 PR[2:0]: LSI / (4 << PR) */
    SS_REG RLR; /* 0x08 RL[11:0] */
    SS_REG SR;  /* 0x0C PVU bit 0, RVU bit 1: update in progress */
} ss_iwdg_t;

#define SS_IWDG_KEY_START  0xCCCCu
#define SS_IWDG_KEY_UNLOCK 0x5555u
#define SS_IWDG_KEY_RELOAD 0xAAAAu

/* ---- Cortex-M4 system control block (ARMv7-M ARM B3.2, base 0xE000 ED00) ---- */
typedef struct {
    SS_REG CPUID;              /* 0x00 */
    SS_REG ICSR;               /* 0x04 */
    SS_REG VTOR;               /* 0x08 */
    SS_REG AIRCR;              /* 0x0C */
    SS_REG SCR;                /* 0x10 */
    SS_REG CCR;                /* 0x14 */
    volatile uint8_t SHPR[12]; /* 0x18 */
    SS_REG SHCSR;              /* 0x24 */
    SS_REG CFSR;               /* 0x28 MMFSR[7:0], BFSR[15:8], UFSR[31:16] */
    SS_REG HFSR;               /* 0x2C */
    SS_REG DFSR;               /* 0x30 */
    SS_REG MMFAR;              /* 0x34 */
    SS_REG BFAR;               /* 0x38 */
    SS_REG AFSR;               /* 0x3C */
} ss_scb_t;

#define SS_SCB_AIRCR_SYSRESET    (0x05FAu << 16 | 1u << 2) /* VECTKEY + SYSRESETREQ */
#define SS_SCB_SHCSR_MEMFAULTENA (1u << 16)
#define SS_SCB_SHCSR_BUSFAULTENA (1u << 17)
#define SS_SCB_SHCSR_USGFAULTENA (1u << 18)
#define SS_SCB_CCR_DIV0_TRP      (1u << 4)
#define SS_SCB_HFSR_DEBUGEVT     (1u << 31)

/* ---- NVIC (ARMv7-M ARM B3.4) ---- */
typedef struct {
    SS_REG ISER[8]; /* 0xE000 E100 */
    SS_REG RESERVED0[24];
    SS_REG ICER[8]; /* 0xE000 E180 */
    SS_REG RESERVED1[24];
    SS_REG ISPR[8]; /* 0xE000 E200 */
    SS_REG RESERVED2[24];
    SS_REG ICPR[8]; /* 0xE000 E280 */
    SS_REG RESERVED3[24];
    SS_REG IABR[8]; /* 0xE000 E300 */
    SS_REG RESERVED4[56];
    volatile uint8_t IPR[240]; /* 0xE000 E400, upper 4 bits used on the STM32F4 */
} ss_nvic_t;

/* STM32F405 interrupt numbers (RM0090 table 61) used by this port. */
enum {
    SS_IRQ_CAN1_TX = 19,
    SS_IRQ_CAN1_RX0 = 20,
    SS_IRQ_CAN1_SCE = 22,
    SS_IRQ_TIM2 = 28,
    SS_IRQ_USART1 = 37,
    SS_IRQ_COUNT = 82
};

/* ---- Addresses (RM0090 table 1, memory map) ---- */
#define SS_TIM2_BASE    0x40000000u
#define SS_IWDG_BASE    0x40003000u
#define SS_CAN1_BASE    0x40006400u
#define SS_USART1_BASE  0x40011000u
#define SS_GPIOA_BASE   0x40020000u
#define SS_GPIOB_BASE   0x40020400u
#define SS_RCC_BASE     0x40023800u
#define SS_FLASH_R_BASE 0x40023C00u
#define SS_SCB_BASE     0xE000ED00u
#define SS_NVIC_BASE    0xE000E100u
#define SS_CPACR_ADDR   0xE000ED88u
#define SS_DHCSR_ADDR   0xE000EDF0u

#define SS_TIM2   ((ss_tim_t *)SS_TIM2_BASE)
#define SS_IWDG   ((ss_iwdg_t *)SS_IWDG_BASE)
#define SS_CAN1   ((ss_can_t *)SS_CAN1_BASE)
#define SS_USART1 ((ss_usart_t *)SS_USART1_BASE)
#define SS_GPIOA  ((ss_gpio_t *)SS_GPIOA_BASE)
#define SS_GPIOB  ((ss_gpio_t *)SS_GPIOB_BASE)
#define SS_RCC    ((ss_rcc_t *)SS_RCC_BASE)
#define SS_FLASH  ((ss_flash_t *)SS_FLASH_R_BASE)
#define SS_SCB    ((ss_scb_t *)SS_SCB_BASE)
#define SS_NVIC   ((ss_nvic_t *)SS_NVIC_BASE)
#define SS_CPACR  (*(volatile uint32_t *)SS_CPACR_ADDR)

/* Layout checks: a wrong offset here would silently program the wrong register. */
_Static_assert(offsetof(ss_rcc_t, AHB1ENR) == 0x30, "RCC AHB1ENR");
_Static_assert(offsetof(ss_rcc_t, APB1ENR) == 0x40, "RCC APB1ENR");
_Static_assert(offsetof(ss_rcc_t, CSR) == 0x74, "RCC CSR");
_Static_assert(offsetof(ss_rcc_t, PLLI2SCFGR) == 0x84, "RCC PLLI2SCFGR");
_Static_assert(offsetof(ss_gpio_t, AFR) == 0x20, "GPIO AFR");
_Static_assert(offsetof(ss_tim_t, CCR1) == 0x34, "TIM CCR1");
_Static_assert(offsetof(ss_tim_t, OR) == 0x50, "TIM OR");
_Static_assert(offsetof(ss_can_t, TX) == 0x180, "CAN TX mailboxes");
_Static_assert(offsetof(ss_can_t, RX) == 0x1B0, "CAN RX FIFO mailboxes");
_Static_assert(offsetof(ss_can_t, FMR) == 0x200, "CAN FMR");
_Static_assert(offsetof(ss_can_t, FA1R) == 0x21C, "CAN FA1R");
_Static_assert(offsetof(ss_can_t, FB) == 0x240, "CAN filter banks");
_Static_assert(offsetof(ss_scb_t, CFSR) == 0x28, "SCB CFSR");
_Static_assert(offsetof(ss_scb_t, BFAR) == 0x38, "SCB BFAR");
_Static_assert(offsetof(ss_nvic_t, ICER) == 0x80, "NVIC ICER");
_Static_assert(offsetof(ss_nvic_t, IPR) == 0x300, "NVIC IPR");

#endif /* SS_STM32F405_REGS_H */
