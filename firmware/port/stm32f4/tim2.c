/* tim2.c: see tim2.h. */
#include "tim2.h"

bool ss_tim2_prescaler(uint32_t timer_clk_hz, uint32_t tick_hz, uint32_t *psc)
{
    if (tick_hz == 0u || timer_clk_hz < tick_hz || timer_clk_hz % tick_hz != 0u ||
        timer_clk_hz / tick_hz > 65536u) {
        return false;
    }
    *psc = timer_clk_hz / tick_hz - 1u;
    return true;
}

bool ss_tim2_init(ss_tim_t *tim, uint32_t timer_clk_hz, uint32_t tick_us)
{
    uint32_t psc;
    if (!ss_tim2_prescaler(timer_clk_hz, SS_TIM2_TICK_HZ, &psc) || tick_us == 0u) {
        return false;
    }
    tim->CR1 = 0u;
    tim->PSC = psc;
    tim->ARR = 0xFFFFFFFFu;
    tim->CCMR1 = SS_TIM_CCMR1_CC1S_TI1 | SS_TIM2_IC_FILTER
                                             << SS_TIM_CCMR1_IC1F_POS; /* CC2: frozen compare */
    tim->CCER = SS_TIM_CCER_CC1E | SS_TIM_CCER_CC1P | SS_TIM_CCER_CC1NP;
    tim->EGR = SS_TIM_EGR_UG; /* load PSC now, not at the first wrap */
    tim->SR = 0u;
    tim->CCR2 = tim->CNT + tick_us;
    tim->DIER = SS_TIM_DIER_CC1IE | SS_TIM_DIER_CC2IE;
    tim->CR1 = SS_TIM_CR1_CEN;
    return true;
}

bool ss_tim2_take_capture(ss_tim_t *tim, uint32_t *t_us, bool *overcapture)
{
    uint32_t sr = tim->SR;
    if ((sr & SS_TIM_SR_CC1IF) == 0u) {
        return false;
    }
    *t_us = tim->CCR1; /* reading CCR1 clears CC1IF */
    *overcapture = (sr & SS_TIM_SR_CC1OF) != 0u;
    if (*overcapture) {
        tim->SR = ~SS_TIM_SR_CC1OF; /* rc_w0 */
    }
    return true;
}

bool ss_tim2_take_tick(ss_tim_t *tim, uint32_t tick_us)
{
    if ((tim->SR & SS_TIM_SR_CC2IF) == 0u) {
        return false;
    }
    tim->SR = ~SS_TIM_SR_CC2IF;
    uint32_t next = tim->CCR2 + tick_us; /* modular: stays exact across the 32-bit wrap */
    if ((int32_t)(next - tim->CNT) <= 0) {
        /* Served late (a debugger halt, a long higher-priority handler): a compare in the past
         * would only match again after a full 71-minute wrap, so restart from now. */
        next = tim->CNT + tick_us;
    }
    tim->CCR2 = next;
    return true;
}
