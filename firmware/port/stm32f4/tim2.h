/* tim2.h: TIM2 as the node's 32-bit 1 MHz timebase, input capture of the foot switch on both edges
 * of PA0 (TIM2_CH1, AF1) and a compare channel (CH2) as the main-loop tick.
 *
 * The capture register CCR1 latches the counter in hardware at the edge; the ISR only reads it, so
 * interrupt latency does not enter the timestamps. The counter runs over its full 32-bit range
 * (ARR = 0xFFFFFFFF), so it wraps every 2^32 us (71.6 min) exactly like the core expects.
 */
#ifndef SS_PORT_TIM2_H
#define SS_PORT_TIM2_H

#include <stdbool.h>
#include <stdint.h>

#include "stm32f405_regs.h"

#define SS_TIM2_TICK_HZ   1000000u
#define SS_TIM2_IC_FILTER 3u /* IC1F=0011: 8 samples at f_CK_INT, about 0.1 us of glitch filter */

/* PSC for tick_hz from the timer kernel clock; false when it does not divide exactly. */
bool ss_tim2_prescaler(uint32_t timer_clk_hz, uint32_t tick_hz, uint32_t *psc);

/* Free-running 1 MHz counter, capture on CH1 both edges, compare tick on CH2 every tick_us. */
bool ss_tim2_init(ss_tim_t *tim, uint32_t timer_clk_hz, uint32_t tick_us);

static inline uint32_t ss_tim2_now(const ss_tim_t *tim)
{
    return tim->CNT;
}

/* ISR helpers. take_capture: true when CH1 captured; *t_us is the latched timestamp and
 * *overcapture says an edge was lost in between (CC1OF). take_tick: true when the CH2 compare fired;
 * re-arms it tick_us later (tick_us after now when it was served too late for that). */
bool ss_tim2_take_capture(ss_tim_t *tim, uint32_t *t_us, bool *overcapture);
bool ss_tim2_take_tick(ss_tim_t *tim, uint32_t tick_us);

#endif /* SS_PORT_TIM2_H */
