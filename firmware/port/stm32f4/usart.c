/* usart.c: see usart.h. */
#include "usart.h"

uint32_t ss_usart_brr(uint32_t pclk_hz, uint32_t baud)
{
    return (pclk_hz + baud / 2u) / baud;
}

void ss_usart_init(ss_usart_t *u, uint32_t pclk_hz, uint32_t baud)
{
    u->CR1 = 0u;
    u->BRR = ss_usart_brr(pclk_hz, baud);
    u->CR1 = SS_USART_CR1_UE | SS_USART_CR1_TE;
}

void ss_usart_write(ss_usart_t *u, const char *s, uint32_t loops_per_char)
{
    for (; *s != '\0'; s++) {
        uint32_t i = 0u;
        while ((u->SR & SS_USART_SR_TXE) == 0u && i < loops_per_char) {
            i++;
        }
        u->DR = (uint8_t)*s;
    }
}
