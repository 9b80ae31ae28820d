/* iwdg.c: see iwdg.h. */
#include "iwdg.h"

bool ss_iwdg_params(uint32_t timeout_ms, uint32_t lsi_hz, uint32_t *pr, uint32_t *rlr)
{
    if (timeout_ms > 100000u || lsi_hz > 100000u) {
        return false; /* beyond any IWDG setting; also keeps the product below 2^32 */
    }
    for (uint32_t code = 0u; code <= 6u; code++) {
        uint32_t counts = timeout_ms * (lsi_hz / 10u) / (100u * (4u << code));
        if (counts >= 1u && counts <= 4096u) {
            *pr = code;
            *rlr = counts - 1u;
            return true;
        }
    }
    return false;
}

bool ss_iwdg_start(ss_iwdg_t *iwdg, uint32_t timeout_ms, uint32_t loops)
{
    uint32_t pr, rlr;
    if (!ss_iwdg_params(timeout_ms, SS_LSI_HZ, &pr, &rlr)) {
        return false;
    }
    iwdg->KR = SS_IWDG_KEY_START;
    iwdg->KR = SS_IWDG_KEY_UNLOCK;
    iwdg->PR = pr;
    iwdg->RLR = rlr;
    bool done = false;
    for (uint32_t i = 0u; i < loops; i++) {
        if ((iwdg->SR & 3u) == 0u) {
            done = true;
            break;
        }
    }
    iwdg->KR = SS_IWDG_KEY_RELOAD;
    return done;
}
