/* clock.c: see clock.h. Register-level only through the blocks passed in, so host tests drive it
 * with fake register blocks. */
#include "clock.h"

#include "text.h"

static bool wait_bits(volatile uint32_t *reg, uint32_t mask, uint32_t want, uint32_t loops)
{
    for (uint32_t i = 0; i < loops; i++) {
        if ((*reg & mask) == want) {
            return true;
        }
    }
    return false;
}

bool ss_clock_pll_factors(uint32_t hse_hz, uint32_t sysclk_hz, ss_pll_factors_t *out)
{
    if (hse_hz < 4000000u || hse_hz > 26000000u || sysclk_hz == 0u || sysclk_hz > 168000000u) {
        return false;
    }
    /* Smallest M first: VCO input as close to 2 MHz as allowed. Only exact VCO inputs (M divides
     * the crystal), which keeps the arithmetic in 32 bits (no 64-bit division pulled in). */
    const uint32_t m_first = (hse_hz + 1999999u) / 2000000u; /* 2..13 for 4..26 MHz */
    for (uint32_t m = 2u; m <= 63u; m++) {
        if (m < m_first || hse_hz % m != 0u || hse_hz / m < 1000000u) {
            continue;
        }
        for (uint32_t p = 2u; p <= 8u; p += 2u) {
            uint32_t vco = sysclk_hz * p; /* <= 1344 MHz: fits */
            const uint32_t vco_in = hse_hz / m;
            if (vco % vco_in != 0u || vco < 100000000u || vco > 432000000u) {
                continue;
            }
            uint32_t n = vco / vco_in;
            if (n < 50u || n > 432u) {
                continue;
            }
            uint32_t q = (vco + 47999999u) / 48000000u; /* USB clock <= 48 MHz */
            if (q < 2u) {
                q = 2u;
            }
            if (q > 15u) {
                continue;
            }
            out->m = (uint8_t)m;
            out->n = (uint16_t)n;
            out->p = (uint8_t)p;
            out->q = (uint8_t)q;
            return true;
        }
    }
    return false;
}

uint32_t ss_clock_flash_latency(uint32_t hclk_hz)
{
    return hclk_hz == 0u ? 0u : (hclk_hz - 1u) / 30000000u;
}

uint32_t ss_clock_apb_divider(uint32_t hclk_hz, uint32_t max_hz)
{
    uint32_t div = 1u;
    while (div < 16u && hclk_hz / div > max_hz) {
        div *= 2u;
    }
    return div;
}

uint32_t ss_clock_ppre_code(uint32_t divider)
{
    switch (divider) {
    case 2u: return 4u;
    case 4u: return 5u;
    case 8u: return 6u;
    case 16u: return 7u;
    default: return 0u;
    }
}

static void set_hsi(ss_rcc_t *rcc, ss_flash_t *flash, const ss_clock_config_t *cfg,
                    ss_clock_status_t *st)
{
    rcc->CR |= SS_RCC_CR_HSION;
    (void)wait_bits(&rcc->CR, SS_RCC_CR_HSIRDY, SS_RCC_CR_HSIRDY, cfg->ready_loops);
    /* HSI, all prescalers /1; the HSI is on from reset, so this cannot leave us without a clock. */
    rcc->CFGR &= ~(SS_RCC_CFGR_SW_MASK | (0xFu << SS_RCC_CFGR_HPRE_POS) |
                   (SS_RCC_CFGR_PRE_MASK << SS_RCC_CFGR_PPRE1_POS) |
                   (SS_RCC_CFGR_PRE_MASK << SS_RCC_CFGR_PPRE2_POS));
    if (!wait_bits(&rcc->CFGR, SS_RCC_CFGR_SWS_MASK, SS_RCC_CFGR_SWS_HSI, cfg->ready_loops)) {
        st->flags |= SS_CLOCK_SWITCH_TIMEOUT;
    }
    rcc->CR &= ~(SS_RCC_CR_PLLON | SS_RCC_CR_HSEON);
    flash->ACR = SS_FLASH_ACR_ICEN | SS_FLASH_ACR_DCEN | SS_FLASH_ACR_PRFTEN; /* 0 WS */
    st->flags |= SS_CLOCK_ON_HSI;
    st->hclk_hz = st->pclk1_hz = st->pclk2_hz = st->tim_apb1_hz = SS_HSI_HZ;
}

void ss_clock_init(ss_rcc_t *rcc, ss_flash_t *flash, const ss_clock_config_t *cfg,
                   ss_clock_status_t *st)
{
    *st = (ss_clock_status_t){0};
    if (!ss_clock_pll_factors(cfg->hse_hz, cfg->sysclk_hz, &st->pll)) {
        st->flags |= SS_CLOCK_BAD_CONFIG;
        set_hsi(rcc, flash, cfg, st);
        return;
    }
    rcc->CR |= SS_RCC_CR_HSEON;
    if (!wait_bits(&rcc->CR, SS_RCC_CR_HSERDY, SS_RCC_CR_HSERDY, cfg->ready_loops)) {
        st->flags |= SS_CLOCK_HSE_TIMEOUT;
        set_hsi(rcc, flash, cfg, st);
        return;
    }
    rcc->CR &= ~SS_RCC_CR_PLLON; /* PLLCFGR may only change with the PLL off */
    rcc->PLLCFGR = (uint32_t)st->pll.m << SS_RCC_PLLCFGR_M_POS |
                   (uint32_t)st->pll.n << SS_RCC_PLLCFGR_N_POS |
                   (uint32_t)(st->pll.p / 2u - 1u) << SS_RCC_PLLCFGR_P_POS |
                   SS_RCC_PLLCFGR_SRC_HSE | (uint32_t)st->pll.q << SS_RCC_PLLCFGR_Q_POS;
    rcc->CR |= SS_RCC_CR_PLLON;
    if (!wait_bits(&rcc->CR, SS_RCC_CR_PLLRDY, SS_RCC_CR_PLLRDY, cfg->ready_loops)) {
        st->flags |= SS_CLOCK_PLL_TIMEOUT;
        set_hsi(rcc, flash, cfg, st);
        return;
    }
    uint32_t hclk = cfg->sysclk_hz;
    uint32_t div1 = ss_clock_apb_divider(hclk, 42000000u);
    uint32_t div2 = ss_clock_apb_divider(hclk, 84000000u);
    /* Wait states before the faster clock, never after (RM0090 3.5.1). */
    flash->ACR =
        ss_clock_flash_latency(hclk) | SS_FLASH_ACR_ICEN | SS_FLASH_ACR_DCEN | SS_FLASH_ACR_PRFTEN;
    uint32_t cfgr = rcc->CFGR;
    cfgr &= ~(SS_RCC_CFGR_SW_MASK | (0xFu << SS_RCC_CFGR_HPRE_POS) |
              (SS_RCC_CFGR_PRE_MASK << SS_RCC_CFGR_PPRE1_POS) |
              (SS_RCC_CFGR_PRE_MASK << SS_RCC_CFGR_PPRE2_POS));
    cfgr |= ss_clock_ppre_code(div1) << SS_RCC_CFGR_PPRE1_POS |
            ss_clock_ppre_code(div2) << SS_RCC_CFGR_PPRE2_POS | SS_RCC_CFGR_SW_PLL;
    rcc->CFGR = cfgr;
    if (!wait_bits(&rcc->CFGR, SS_RCC_CFGR_SWS_MASK, SS_RCC_CFGR_SWS_PLL, cfg->ready_loops)) {
        st->flags |= SS_CLOCK_SWITCH_TIMEOUT;
        set_hsi(rcc, flash, cfg, st);
        return;
    }
    st->hclk_hz = hclk;
    st->pclk1_hz = hclk / div1;
    st->pclk2_hz = hclk / div2;
    st->tim_apb1_hz = div1 == 1u ? st->pclk1_hz : 2u * st->pclk1_hz;
}

void ss_clock_describe(const ss_clock_status_t *st, char *buf, uint32_t len)
{
    const char *why = (st->flags & SS_CLOCK_BAD_CONFIG)       ? "bad-config"
                      : (st->flags & SS_CLOCK_HSE_TIMEOUT)    ? "hse-timeout"
                      : (st->flags & SS_CLOCK_PLL_TIMEOUT)    ? "pll-timeout"
                      : (st->flags & SS_CLOCK_SWITCH_TIMEOUT) ? "switch-timeout"
                                                              : "";
    ss_text_t t;
    ss_text_init(&t, buf, len);
    ss_text_str(&t, "clock: ");
    ss_text_u32(&t, st->hclk_hz / 1000000u);
    if (st->flags & SS_CLOCK_ON_HSI) {
        ss_text_str(&t, " MHz HSI (fallback: ");
        ss_text_str(&t, why);
        ss_text_str(&t, ")");
    } else {
        ss_text_str(&t, " MHz HSE+PLL");
    }
}
