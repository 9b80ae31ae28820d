/* usart.h: USART1 TX on PA9 (AF7), 115200 8N1, for the boot and fault report lines only
 * (polled with a timeout per character; never used from an interrupt handler). */
#ifndef SS_PORT_USART_H
#define SS_PORT_USART_H

#include <stdint.h>

#include "stm32f405_regs.h"

/* BRR for 16x oversampling: pclk / baud rounded to nearest (mantissa.fraction in 1/16). */
uint32_t ss_usart_brr(uint32_t pclk_hz, uint32_t baud);
void ss_usart_init(ss_usart_t *u, uint32_t pclk_hz, uint32_t baud);
void ss_usart_write(ss_usart_t *u, const char *s, uint32_t loops_per_char);

#endif /* SS_PORT_USART_H */
