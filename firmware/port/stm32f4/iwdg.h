/* iwdg.h: the independent watchdog, clocked by the ~32 kHz LSI (17..47 kHz over temperature and
 * parts, RM0090 / datasheet). Once started it cannot be stopped; the main loop kicks it every pass. */
#ifndef SS_PORT_IWDG_H
#define SS_PORT_IWDG_H

#include <stdbool.h>
#include <stdint.h>

#include "stm32f405_regs.h"

#define SS_LSI_HZ 32000u

/* Smallest prescaler (PR code 0..6, divider 4 << PR) whose 12-bit reload reaches timeout_ms. */
bool ss_iwdg_params(uint32_t timeout_ms, uint32_t lsi_hz, uint32_t *pr, uint32_t *rlr);

/* Starts the watchdog; false when the PR/RLR update did not complete in `loops` polls (it still
 * runs, with whatever prescaler took effect). */
bool ss_iwdg_start(ss_iwdg_t *iwdg, uint32_t timeout_ms, uint32_t loops);

static inline void ss_iwdg_kick(ss_iwdg_t *iwdg)
{
    iwdg->KR = SS_IWDG_KEY_RELOAD;
}

#endif /* SS_PORT_IWDG_H */
