/* main.c: the slipsense node on an STM32F405.
 *
 * Pins: PA0 foot switch (TIM2_CH1, AF1, pull-up: closed = low), PA9 USART1 TX (AF7, 115200 8N1,
 * boot and fault lines), PB8 CAN1 RX / PB9 CAN1 TX (AF9, 1 Mbit/s).
 * Boot: fault record from the last reset (if any), clocks, "slipsense alive" with the clock status
 * on USART1 and semihosting, then timer, CAN and watchdog. Loop: drain received frames into the
 * application, ss_app_poll(now), kick the watchdog, sleep until the next interrupt (the TIM2 CH2
 * tick wakes it every millisecond at least).
 */
#include <stdbool.h>
#include <stdint.h>

#include "bxcan.h"
#include "clock.h"
#include "fault.h"
#include "iwdg.h"
#include "ss_linked_model.h"
#include "semihost.h"
#include "slipsense.h"
#include "ss_app.h"
#include "stm32f405_regs.h"
#include "text.h"
#include "tim2.h"
#include "usart.h"

/* Board and robot configuration (one place). */
#define SS_BOARD_HSE_HZ      8000000u
#define SS_BOARD_SYSCLK_HZ   168000000u
#define SS_BOARD_CAN_BITRATE 1000000u
#define SS_BOARD_UART_BAUD   115200u
#define SS_BOARD_TICK_US     1000u
#define SS_BOARD_IWDG_MS     500u
#define SS_BOARD_READY_LOOPS 200000u /* per ready flag, ~10 ms at 16 MHz */
#define SS_FOOT_PIN          0u      /* PA0 */

static ss_app_t g_app;
static ss_bxcan_t g_can;
static volatile uint32_t g_wake;
static volatile uint32_t g_overcaptures;
__attribute__((section(".noinit"))) static uint32_t g_boot_count;

static void say(const char *line)
{
    ss_usart_write(SS_USART1, line, 10000u);
    ss_usart_write(SS_USART1, "\r\n", 10000u);
    ss_sh_write0(line);
    ss_sh_write0("\n");
}

static void gpio_af(ss_gpio_t *g, uint32_t pin, uint32_t af, uint32_t pupd)
{
    g->MODER = (g->MODER & ~(3u << (2u * pin))) | 2u << (2u * pin);
    g->PUPDR = (g->PUPDR & ~(3u << (2u * pin))) | pupd << (2u * pin);
    g->AFR[pin / 8u] = (g->AFR[pin / 8u] & ~(0xFu << (4u * (pin % 8u)))) | af << (4u * (pin % 8u));
}

static void nvic_enable(uint32_t irq, uint8_t prio)
{
    SS_NVIC->IPR[irq] = (uint8_t)(prio << 4);
    SS_NVIC->ISER[irq / 32u] = 1u << (irq % 32u);
}

static uint8_t draw_boot_id(void)
{
    /* A counter in .noinit: power-up SRAM contents differ per board and per power cycle, and the
     * counter steps at every reset. (The factory unique id at 0x1FFF7A10 would be better on a
     * board, but QEMU's netduinoplus2 does not map it and the read faults there.) */
    uint32_t h = 2166136261u;
    uint32_t c = ++g_boot_count;
    for (uint32_t b = 0u; b < 4u; b++) {
        h = (h ^ ((c >> (8u * b)) & 0xFFu)) * 16777619u;
    }
    return (uint8_t)(h ^ (h >> 8) ^ (h >> 16) ^ (h >> 24));
}

static void report_reset(void)
{
    char line[128];
    ss_fault_record_t rec;
    ss_text_t t;
    uint32_t csr = SS_RCC->CSR;
    ss_text_init(&t, line, sizeof line);
    ss_text_str(&t, "reset:");
    ss_text_str(&t, (csr & SS_RCC_CSR_IWDGRSTF) ? " watchdog" : "");
    ss_text_str(&t, (csr & SS_RCC_CSR_SFTRSTF) ? " software" : "");
    ss_text_str(&t, (csr & SS_RCC_CSR_PORRSTF) ? " power-on" : "");
    ss_text_str(&t, (csr & SS_RCC_CSR_PINRSTF) ? " pin" : "");
    ss_text_str(&t, (csr & SS_RCC_CSR_BORRSTF) ? " brown-out" : "");
    SS_RCC->CSR = csr | SS_RCC_CSR_RMVF;
    say(line);
    if (ss_fault_take(&ss_fault_noinit, &rec)) {
        ss_fault_describe(&rec, line, sizeof line);
        say(line);
    }
}

void TIM2_IRQHandler(void);
void TIM2_IRQHandler(void)
{
    uint32_t t_us;
    bool lost;
    if (ss_tim2_take_capture(SS_TIM2, &t_us, &lost)) {
        /* The level after the edge tells which edge it was; a lost edge shows up to the core as
         * two edges of the same kind in a row (its missing-edge path). */
        bool closed = (SS_GPIOA->IDR & (1u << SS_FOOT_PIN)) == 0u;
        if (lost) {
            g_overcaptures++;
        }
        (void)ss_app_on_edge(&g_app, t_us, closed);
    }
    (void)ss_tim2_take_tick(SS_TIM2, SS_BOARD_TICK_US);
    g_wake = 1u;
}

void CAN1_RX0_IRQHandler(void);
void CAN1_RX0_IRQHandler(void)
{
    ss_bxcan_rx_isr(&g_can);
    g_wake = 1u;
}

int main(void)
{
    static const ss_clock_config_t clock_cfg = {SS_BOARD_HSE_HZ, SS_BOARD_SYSCLK_HZ,
                                                SS_BOARD_READY_LOOPS};
    static const uint16_t rx_ids[] = {SLIPSENSE_LEG_COMMAND_FRAME_ID,
                                      SLIPSENSE_TIMING_BIAS_COMMAND_FRAME_ID};
    ss_clock_status_t clk;
    char line[96];

    ss_clock_init(SS_RCC, SS_FLASH, &clock_cfg, &clk);
    SS_RCC->AHB1ENR |= SS_RCC_AHB1ENR_GPIOAEN | SS_RCC_AHB1ENR_GPIOBEN | SS_RCC_AHB1ENR_CCMEN;
    SS_RCC->APB1ENR |= SS_RCC_APB1ENR_TIM2EN | SS_RCC_APB1ENR_CAN1EN;
    SS_RCC->APB2ENR |= SS_RCC_APB2ENR_USART1EN;
    gpio_af(SS_GPIOA, 9u, 7u, 0u);          /* USART1 TX */
    gpio_af(SS_GPIOA, SS_FOOT_PIN, 1u, 1u); /* TIM2_CH1, pull-up */
    gpio_af(SS_GPIOB, 8u, 9u, 1u);          /* CAN1 RX, pull-up keeps it recessive */
    gpio_af(SS_GPIOB, 9u, 9u, 0u);          /* CAN1 TX */
    ss_usart_init(SS_USART1, clk.pclk2_hz, SS_BOARD_UART_BAUD);

    report_reset();
    ss_clock_describe(&clk, line, sizeof line);
    ss_text_t t;
    char alive[128];
    ss_text_init(&t, alive, sizeof alive);
    ss_text_str(&t, "slipsense alive, ");
    ss_text_str(&t, line);
    say(alive);

    ss_app_config_t cfg;
    ss_app_config_defaults(&cfg); /* debounce, timeouts, default command: the core's */
    cfg.send = ss_bxcan_send;
    cfg.send_ctx = &g_can;
    cfg.boot_id = draw_boot_id();
    /* the robot the linked model was exported for: its leg is the longest command accepted */
    cfg.leg_length_max_raw = (uint16_t)(SS_LINKED_MODEL_LEG_LENGTH_M * 1e4 + 0.5);
    if (cfg.default_leg_length_raw > cfg.leg_length_max_raw) {
        cfg.default_leg_length_raw = cfg.leg_length_max_raw;
    }
    cfg.robot_hash = SS_LINKED_MODEL_ROBOT_HASH;
    cfg.timing_bias_floor_us = SS_LINKED_MODEL_BIAS_FLOOR_US; /* TIMING_BIAS.Implausible */
    bool app_ok = ss_app_init(&g_app, &SS_LINKED_MODEL, &cfg);

    uint32_t can_status = ss_bxcan_init(&g_can, SS_CAN1, clk.pclk1_hz, SS_BOARD_CAN_BITRATE, rx_ids,
                                        sizeof rx_ids / sizeof rx_ids[0], SS_BOARD_READY_LOOPS);
    bool tim_ok = ss_tim2_init(SS_TIM2, clk.tim_apb1_hz, SS_BOARD_TICK_US);
    ss_text_init(&t, alive, sizeof alive);
    ss_text_str(&t, "init: app ");
    ss_text_str(&t, app_ok ? "ok" : "model-rejected");
    ss_text_str(&t, ", can ");
    ss_text_str(&t, can_status == SS_BXCAN_OK ? "ok" : "status ");
    if (can_status != SS_BXCAN_OK) {
        ss_text_hex(&t, can_status);
    }
    ss_text_str(&t, tim_ok ? ", tim2 ok" : ", tim2 bad-clock");
    say(alive);
    /* which network, made for which robot: what NODE_IDENTITY says on the bus */
    ss_text_init(&t, alive, sizeof alive);
    ss_text_str(&t, "model " SS_LINKED_MODEL_NAME " id ");
    ss_text_hex(&t, SS_LINKED_MODEL.model_id);
    ss_text_str(&t, ", robot ");
    ss_text_hex(&t, cfg.robot_hash);
    ss_text_str(&t, ", leg ");
    ss_text_u32(&t, cfg.leg_length_max_raw);
    ss_text_str(&t, " x 0.1 mm");
    say(alive);

    nvic_enable(SS_IRQ_TIM2, 1u); /* capture timestamps are latched in hardware anyway */
    nvic_enable(SS_IRQ_CAN1_RX0, 2u);
    (void)ss_iwdg_start(SS_IWDG, SS_BOARD_IWDG_MS, SS_BOARD_READY_LOOPS);
    say("running");

    for (;;) {
        ss_can_frame_t f;
        while (ss_bxcan_pop(&g_can, &f)) {
            (void)ss_app_on_can_rx(&g_app, &f);
        }
        ss_app_set_rx_lost(&g_app, g_can.rx_dropped);
        ss_app_poll(&g_app, ss_tim2_now(SS_TIM2));
        ss_iwdg_kick(SS_IWDG);
        /* Sleep only if no interrupt came since the last pass: with PRIMASK set, WFI still wakes
         * on a pending interrupt, which then runs right after cpsie. */
        __asm volatile("cpsid i" ::: "memory");
        if (g_wake == 0u) {
            __asm volatile("dsb\n\twfi" ::: "memory");
        }
        g_wake = 0u;
        __asm volatile("cpsie i" ::: "memory");
    }
}
