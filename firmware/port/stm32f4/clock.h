/* clock.h: STM32F405 clock tree, HSE crystal -> PLL -> SYSCLK, with a timeout on every ready flag.
 *
 * Default: 8 MHz HSE, PLLM=4 (2 MHz VCO input), PLLN=168 (336 MHz VCO), PLLP=2 (168 MHz SYSCLK),
 * PLLQ=7 (48 MHz for USB), AHB /1 (168 MHz), APB1 /4 (42 MHz, timers x2 = 84 MHz), APB2 /2
 * (84 MHz), 5 flash wait states. Any step that times out leaves the core on the 16 MHz HSI (all
 * buses 16 MHz) and says so in ss_clock_status_t: the firmware keeps running (QEMU's netduinoplus2
 * does not emulate the RCC ready flags, so this path is exercised there on every boot).
 */
#ifndef SS_PORT_CLOCK_H
#define SS_PORT_CLOCK_H

#include <stdbool.h>
#include <stdint.h>

#include "stm32f405_regs.h"

#define SS_HSI_HZ 16000000u

typedef struct {
    uint32_t hse_hz;      /* crystal, 4..26 MHz */
    uint32_t sysclk_hz;   /* target SYSCLK = HCLK, <= 168 MHz */
    uint32_t ready_loops; /* polls of each ready flag before giving up */
} ss_clock_config_t;

#define SS_CLOCK_CONFIG_DEFAULT                                                                    \
    {                                                                                              \
        8000000u, 168000000u, 200000u                                                              \
    }

typedef struct {
    uint8_t m, p, q; /* PLLM 2..63, PLLP 2/4/6/8, PLLQ 2..15 */
    uint16_t n;      /* PLLN 50..432 */
} ss_pll_factors_t;

enum {
    SS_CLOCK_OK = 0,
    SS_CLOCK_BAD_CONFIG = 1u << 0, /* no PLL factors reach sysclk_hz from hse_hz */
    SS_CLOCK_HSE_TIMEOUT = 1u << 1,
    SS_CLOCK_PLL_TIMEOUT = 1u << 2,
    SS_CLOCK_SWITCH_TIMEOUT = 1u << 3,
    SS_CLOCK_ON_HSI = 1u << 4 /* fallback: running from the 16 MHz HSI */
};

typedef struct {
    uint32_t flags; /* SS_CLOCK_* */
    uint32_t hclk_hz, pclk1_hz, pclk2_hz;
    uint32_t tim_apb1_hz; /* TIM2 kernel clock: pclk1, x2 when the APB1 prescaler is not 1 */
    ss_pll_factors_t pll;
} ss_clock_status_t;

/* PLL factors for sysclk from hse (pure): VCO input 1..2 MHz (2 preferred: lowest jitter), VCO
 * output 100..432 MHz, USB clock <= 48 MHz. Returns false when no exact solution exists. */
bool ss_clock_pll_factors(uint32_t hse_hz, uint32_t sysclk_hz, ss_pll_factors_t *out);

/* Flash wait states for HCLK at 2.7..3.6 V (RM0090 table 10: one per 30 MHz). */
uint32_t ss_clock_flash_latency(uint32_t hclk_hz);

/* APB prescaler field (PPRE code) and resulting divider for a bus limit. */
uint32_t ss_clock_apb_divider(uint32_t hclk_hz, uint32_t max_hz);
uint32_t ss_clock_ppre_code(uint32_t divider);

/* Programs the clock tree through the given register blocks; never blocks longer than
 * cfg->ready_loops polls per flag. */
void ss_clock_init(ss_rcc_t *rcc, ss_flash_t *flash, const ss_clock_config_t *cfg,
                   ss_clock_status_t *status);

/* One line "clock: 168 MHz HSE+PLL" or "clock: 16 MHz HSI (fallback: hse-timeout)". */
void ss_clock_describe(const ss_clock_status_t *status, char *buf, uint32_t len);

#endif /* SS_PORT_CLOCK_H */
