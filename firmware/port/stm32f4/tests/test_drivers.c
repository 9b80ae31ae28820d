/* Host tests of the STM32F405 driver logic against fake register blocks (plain RAM structs with
 * the hardware layout). Expected values are worked out by hand from RM0090, not by the code. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#include "bxcan.h"
#include "clock.h"
#include "fault.h"
#include "iwdg.h"
#include "text.h"
#include "tim2.h"
#include "usart.h"

/* ---- clock ---- */

static void test_pll_factors_8mhz_crystal(void **state)
{
    (void)state;
    ss_pll_factors_t f;
    assert_true(ss_clock_pll_factors(8000000u, 168000000u, &f));
    /* 8 MHz / 4 = 2 MHz VCO in, x168 = 336 MHz VCO, /2 = 168 MHz, /7 = 48 MHz USB */
    assert_int_equal(f.m, 4);
    assert_int_equal(f.n, 168);
    assert_int_equal(f.p, 2);
    assert_int_equal(f.q, 7);
}

static void test_pll_factors_25mhz_and_impossible(void **state)
{
    (void)state;
    ss_pll_factors_t f;
    /* 25 MHz: no M in 13..24 gives an integer N; M=25 (1 MHz), N=336, P=2. */
    assert_true(ss_clock_pll_factors(25000000u, 168000000u, &f));
    assert_int_equal(f.m, 25);
    assert_int_equal(f.n, 336);
    assert_int_equal(f.p, 2);
    assert_int_equal(f.q, 7);
    assert_false(ss_clock_pll_factors(3000000u, 168000000u, &f)); /* crystal below 4 MHz */
    assert_false(ss_clock_pll_factors(8000000u, 180000000u, &f)); /* above the F405 limit */
}

static void test_flash_latency_and_apb(void **state)
{
    (void)state;
    assert_int_equal(ss_clock_flash_latency(168000000u), 5);
    assert_int_equal(ss_clock_flash_latency(30000000u), 0);
    assert_int_equal(ss_clock_flash_latency(30000001u), 1);
    assert_int_equal(ss_clock_flash_latency(16000000u), 0);
    assert_int_equal(ss_clock_apb_divider(168000000u, 42000000u), 4);
    assert_int_equal(ss_clock_apb_divider(168000000u, 84000000u), 2);
    assert_int_equal(ss_clock_apb_divider(16000000u, 42000000u), 1);
    assert_int_equal(ss_clock_ppre_code(4u), 5);
    assert_int_equal(ss_clock_ppre_code(2u), 4);
    assert_int_equal(ss_clock_ppre_code(1u), 0);
}

static const ss_clock_config_t k_clock_cfg = SS_CLOCK_CONFIG_DEFAULT;

static void test_clock_init_all_ready(void **state)
{
    (void)state;
    ss_rcc_t rcc;
    ss_flash_t flash;
    ss_clock_status_t st;
    memset(&rcc, 0, sizeof rcc);
    memset(&flash, 0, sizeof flash);
    /* The fake has every ready flag and the switch status already showing the PLL. */
    rcc.CR = SS_RCC_CR_HSIRDY | SS_RCC_CR_HSERDY | SS_RCC_CR_PLLRDY;
    rcc.CFGR = SS_RCC_CFGR_SWS_PLL;
    ss_clock_init(&rcc, &flash, &k_clock_cfg, &st);
    assert_int_equal(st.flags, SS_CLOCK_OK);
    assert_int_equal(rcc.PLLCFGR, 0x07402A04u); /* Q=7, SRC=HSE, P=/2, N=168, M=4 */
    assert_true(rcc.CR & SS_RCC_CR_HSEON);
    assert_true(rcc.CR & SS_RCC_CR_PLLON);
    assert_int_equal(rcc.CFGR & 3u, 2u);          /* SW = PLL */
    assert_int_equal((rcc.CFGR >> 10) & 7u, 5u);  /* APB1 /4 */
    assert_int_equal((rcc.CFGR >> 13) & 7u, 4u);  /* APB2 /2 */
    assert_int_equal((rcc.CFGR >> 4) & 0xFu, 0u); /* AHB /1 */
    assert_int_equal(flash.ACR & 0xFu, 5u);
    assert_int_equal(flash.ACR & 0x700u, 0x700u); /* prefetch, I and D cache */
    assert_int_equal(st.hclk_hz, 168000000u);
    assert_int_equal(st.pclk1_hz, 42000000u);
    assert_int_equal(st.pclk2_hz, 84000000u);
    assert_int_equal(st.tim_apb1_hz, 84000000u);
    char line[64];
    ss_clock_describe(&st, line, sizeof line);
    assert_string_equal(line, "clock: 168 MHz HSE+PLL");
}

static void test_clock_init_no_crystal_falls_back(void **state)
{
    (void)state;
    ss_rcc_t rcc;
    ss_flash_t flash;
    ss_clock_status_t st;
    memset(&rcc, 0, sizeof rcc);
    memset(&flash, 0, sizeof flash);
    ss_clock_config_t cfg = k_clock_cfg;
    cfg.ready_loops = 100u; /* like QEMU: no ready flag ever rises */
    ss_clock_init(&rcc, &flash, &cfg, &st);
    assert_int_equal(st.flags, SS_CLOCK_HSE_TIMEOUT | SS_CLOCK_ON_HSI);
    assert_int_equal(st.hclk_hz, 16000000u);
    assert_int_equal(st.pclk1_hz, 16000000u);
    assert_int_equal(st.tim_apb1_hz, 16000000u);
    assert_false(rcc.CR & SS_RCC_CR_HSEON);
    assert_int_equal(rcc.CFGR & 3u, 0u); /* SW = HSI */
    assert_int_equal(flash.ACR & 0xFu, 0u);
    char line[64];
    ss_clock_describe(&st, line, sizeof line);
    assert_string_equal(line, "clock: 16 MHz HSI (fallback: hse-timeout)");
}

static void test_clock_init_pll_timeout(void **state)
{
    (void)state;
    ss_rcc_t rcc;
    ss_flash_t flash;
    ss_clock_status_t st;
    memset(&rcc, 0, sizeof rcc);
    memset(&flash, 0, sizeof flash);
    rcc.CR = SS_RCC_CR_HSERDY;
    ss_clock_config_t cfg = k_clock_cfg;
    cfg.ready_loops = 100u;
    ss_clock_init(&rcc, &flash, &cfg, &st);
    assert_int_equal(st.flags, SS_CLOCK_PLL_TIMEOUT | SS_CLOCK_ON_HSI);
    assert_false(rcc.CR & SS_RCC_CR_PLLON);
    assert_int_equal(st.hclk_hz, 16000000u);
}

/* ---- bxCAN ---- */

static void test_bit_timing(void **state)
{
    (void)state;
    ss_bxcan_timing_t t;
    assert_true(ss_bxcan_bit_timing(42000000u, 1000000u, 875u, &t));
    /* 14 tq of 71.4 ns: 1 + 11 + 2, sample point 85.7 % (21 tq would reach at most 81 %) */
    assert_int_equal(t.brp, 3);
    assert_int_equal(t.ts1, 11);
    assert_int_equal(t.ts2, 2);
    assert_int_equal(t.sjw, 1);
    assert_int_equal(ss_bxcan_btr(&t), 0x001A0002u);
    assert_true(ss_bxcan_bit_timing(16000000u, 1000000u, 875u, &t));
    assert_int_equal(t.brp, 1);
    assert_int_equal(t.ts1, 13);
    assert_int_equal(t.ts2, 2);
    assert_int_equal(ss_bxcan_btr(&t), 0x001C0000u);
    assert_false(ss_bxcan_bit_timing(1000000u, 1000000u, 875u, &t)); /* < 8 tq per bit */
    assert_false(ss_bxcan_bit_timing(42000000u, 0u, 875u, &t));
}

static void test_filter_words(void **state)
{
    (void)state;
    uint32_t fr[4] = {0};
    const uint16_t one[] = {0x100};
    assert_int_equal(ss_bxcan_filter_words(one, 1u, fr, 2u), 1u);
    assert_int_equal(fr[0], 0x20002000u); /* 0x100 << 5 in both halves */
    assert_int_equal(fr[1], 0x20002000u);
    const uint16_t five[] = {0x080, 0x081, 0x100, 0x7FF, 0x001};
    assert_int_equal(ss_bxcan_filter_words(five, 5u, fr, 2u), 2u);
    assert_int_equal(fr[0], 0x10201000u);
    assert_int_equal(fr[1], 0xFFE02000u);
    assert_int_equal(fr[2], 0x10000020u); /* slot 5 = 0x001, the rest repeat 0x080 */
    assert_int_equal(fr[3], 0x10001000u);
    const uint16_t bad[] = {0x800};
    assert_int_equal(ss_bxcan_filter_words(bad, 1u, fr, 2u), 0u);
    const uint16_t nine[9] = {1, 2, 3, 4, 5, 6, 7, 8, 9};
    assert_int_equal(ss_bxcan_filter_words(nine, 9u, fr, 2u), 0u);
}

static void test_can_init_timeouts_and_registers(void **state)
{
    (void)state;
    static ss_can_t regs;
    static ss_bxcan_t can;
    const uint16_t ids[] = {0x100};
    memset(&regs, 0, sizeof regs);
    /* INAK never rises (QEMU: the CAN block is not emulated). */
    assert_int_equal(ss_bxcan_init(&can, &regs, 42000000u, 1000000u, ids, 1u, 50u),
                     SS_BXCAN_INIT_TIMEOUT);
    /* INAK stuck at 1: init mode reached, but the controller never leaves it (no bus). */
    memset(&regs, 0, sizeof regs);
    regs.MSR = SS_CAN_MSR_INAK;
    regs.FMR = SS_CAN_FMR_FINIT;
    assert_int_equal(ss_bxcan_init(&can, &regs, 42000000u, 1000000u, ids, 1u, 50u),
                     SS_BXCAN_SYNC_TIMEOUT);
    assert_int_equal(regs.BTR, 0x001A0002u);
    assert_int_equal(regs.FM1R & 1u, 1u);
    assert_int_equal(regs.FS1R & 1u, 0u);
    assert_int_equal(regs.FA1R & 1u, 1u);
    assert_int_equal(regs.FB[0].FR1, 0x20002000u);
    assert_int_equal(regs.FMR & SS_CAN_FMR_FINIT, 0u);
    assert_int_equal(regs.IER, SS_CAN_IER_FMPIE0 | SS_CAN_IER_FOVIE0);
    assert_int_equal(regs.MCR & SS_CAN_MCR_INRQ, 0u);
    assert_true(regs.MCR & SS_CAN_MCR_ABOM);
    const uint16_t bad[] = {0x900};
    assert_int_equal(ss_bxcan_init(&can, &regs, 42000000u, 1000000u, bad, 1u, 50u),
                     SS_BXCAN_BAD_FILTER);
}

static void test_can_send_mailboxes(void **state)
{
    (void)state;
    static ss_can_t regs;
    static ss_bxcan_t can;
    memset(&regs, 0, sizeof regs);
    can.regs = &regs;
    ss_can_frame_t f = {0x180, 8, {1, 2, 3, 4, 5, 6, 7, 8}};
    regs.TSR = 7u << 26; /* all three empty, CODE = 0 */
    assert_true(ss_bxcan_send(&can, &f));
    assert_int_equal(regs.TX[0].TIR, 0x180u << 21 | 1u);
    assert_int_equal(regs.TX[0].TDTR, 8u);
    assert_int_equal(regs.TX[0].TDLR, 0x04030201u);
    assert_int_equal(regs.TX[0].TDHR, 0x08070605u);
    regs.TSR = 1u << 28 | 2u << 24; /* only mailbox 2 empty */
    f.len = 3;
    assert_true(ss_bxcan_send(&can, &f));
    assert_int_equal(regs.TX[2].TDTR, 3u);
    assert_int_equal(regs.TX[2].TDLR, 0x00030201u);
    regs.TSR = 0u; /* all busy: non-blocking refusal */
    assert_false(ss_bxcan_send(&can, &f));
    regs.TSR = 7u << 26;
    f.len = 9;
    assert_false(ss_bxcan_send(&can, &f));
}

static void put_rx(ss_can_t *regs, uint32_t id, uint32_t dlc, uint32_t lo, uint32_t hi)
{
    regs->RX[0].RIR = id << 21;
    regs->RX[0].RDTR = dlc;
    regs->RX[0].RDLR = lo;
    regs->RX[0].RDHR = hi;
    regs->RF0R = 1u; /* FMP0 = 1; the ISR's RFOM0 write clears it in this fake */
}

static void test_can_rx_ring(void **state)
{
    (void)state;
    static ss_can_t regs;
    static ss_bxcan_t can;
    ss_can_frame_t f;
    memset(&regs, 0, sizeof regs);
    memset(&can, 0, sizeof can);
    can.regs = &regs;
    assert_false(ss_bxcan_pop(&can, &f));
    for (uint32_t i = 0; i < SS_BXCAN_RX_RING + 1u; i++) {
        put_rx(&regs, 0x100, 8, 0x11223344u + i, 0x55667788u);
        ss_bxcan_rx_isr(&can);
    }
    assert_int_equal(can.rx_dropped, 1u);           /* the ninth did not fit */
    regs.RX[0].RIR = 0x100u << 21 | SS_CAN_RIR_IDE; /* extended: never queued */
    regs.RF0R = 1u;
    ss_bxcan_rx_isr(&can);
    for (uint32_t i = 0; i < SS_BXCAN_RX_RING; i++) {
        assert_true(ss_bxcan_pop(&can, &f));
        assert_int_equal(f.id, 0x100u);
        assert_int_equal(f.len, 8u);
        assert_int_equal(f.data[0], (uint8_t)(0x44u + i));
        assert_int_equal(f.data[3], 0x11u);
        assert_int_equal(f.data[4], 0x88u);
        assert_int_equal(f.data[7], 0x55u);
    }
    assert_false(ss_bxcan_pop(&can, &f));
    regs.RF0R = SS_CAN_RF0R_FOVR0; /* hardware overrun, FIFO otherwise empty */
    ss_bxcan_rx_isr(&can);
    assert_int_equal(can.rx_dropped, 2u);
    put_rx(&regs, 0x7FF, 15, 0, 0); /* DLC above 8 is clamped */
    ss_bxcan_rx_isr(&can);
    assert_true(ss_bxcan_pop(&can, &f));
    assert_int_equal(f.id, 0x7FFu);
    assert_int_equal(f.len, 8u);
}

/* ---- TIM2 ---- */

static void test_tim2(void **state)
{
    (void)state;
    uint32_t psc = 0;
    assert_true(ss_tim2_prescaler(84000000u, 1000000u, &psc));
    assert_int_equal(psc, 83u);
    assert_true(ss_tim2_prescaler(16000000u, 1000000u, &psc));
    assert_int_equal(psc, 15u);
    assert_false(ss_tim2_prescaler(100000u, 1000000u, &psc));
    assert_false(ss_tim2_prescaler(84500000u, 1000000u, &psc));

    ss_tim_t tim;
    memset(&tim, 0, sizeof tim);
    tim.CNT = 500u;
    assert_true(ss_tim2_init(&tim, 84000000u, 1000u));
    assert_int_equal(tim.PSC, 83u);
    assert_int_equal(tim.ARR, 0xFFFFFFFFu);
    assert_int_equal(tim.CCMR1, 0x31u); /* CC1S = TI1, IC1F = 0011 */
    assert_int_equal(tim.CCER, 0x0Bu);  /* CC1E | CC1P | CC1NP: both edges */
    assert_int_equal(tim.DIER, 0x06u);  /* CC1IE | CC2IE */
    assert_int_equal(tim.CCR2, 1500u);
    assert_int_equal(tim.CR1, 1u);
    assert_false(ss_tim2_init(&tim, 84500000u, 1000u));

    uint32_t t = 0;
    bool lost = true;
    tim.SR = 0u;
    assert_false(ss_tim2_take_capture(&tim, &t, &lost));
    tim.SR = SS_TIM_SR_CC1IF;
    tim.CCR1 = 0xFFFFFFF0u;
    assert_true(ss_tim2_take_capture(&tim, &t, &lost));
    assert_int_equal(t, 0xFFFFFFF0u);
    assert_false(lost);
    tim.SR = SS_TIM_SR_CC1IF | SS_TIM_SR_CC1OF;
    assert_true(ss_tim2_take_capture(&tim, &t, &lost));
    assert_true(lost);
    assert_int_equal(tim.SR, ~SS_TIM_SR_CC1OF); /* rc_w0: only the overcapture flag cleared */

    tim.SR = SS_TIM_SR_CC2IF;
    tim.CCR2 = 0xFFFFFF00u;
    tim.CNT = 0xFFFFFF10u;
    assert_true(ss_tim2_take_tick(&tim, 1000u));
    assert_int_equal(tim.CCR2, 0x2E8u); /* 0xFFFFFF00 + 1000 mod 2^32 */
    tim.SR = SS_TIM_SR_CC2IF;
    tim.CCR2 = 1000u;
    tim.CNT = 5000u; /* served 4 ms late: the next compare would be in the past */
    assert_true(ss_tim2_take_tick(&tim, 1000u));
    assert_int_equal(tim.CCR2, 6000u);
    tim.SR = 0u;
    assert_false(ss_tim2_take_tick(&tim, 1000u));
}

/* ---- IWDG, USART ---- */

static void test_iwdg(void **state)
{
    (void)state;
    uint32_t pr = 9, rlr = 9;
    assert_true(ss_iwdg_params(500u, 32000u, &pr, &rlr));
    assert_int_equal(pr, 0u); /* /4: 8 kHz, 4000 counts */
    assert_int_equal(rlr, 3999u);
    assert_true(ss_iwdg_params(4000u, 32000u, &pr, &rlr));
    assert_int_equal(pr, 3u); /* /32: 1 kHz, 4000 counts */
    assert_int_equal(rlr, 3999u);
    assert_false(ss_iwdg_params(100000u, 32000u, &pr, &rlr)); /* > 32.8 s at /256 */

    ss_iwdg_t w;
    memset(&w, 0, sizeof w);
    assert_true(ss_iwdg_start(&w, 500u, 10u));
    assert_int_equal(w.PR, 0u);
    assert_int_equal(w.RLR, 3999u);
    assert_int_equal(w.KR, SS_IWDG_KEY_RELOAD);
    w.SR = 3u; /* update never completes */
    assert_false(ss_iwdg_start(&w, 500u, 10u));
    ss_iwdg_kick(&w);
    assert_int_equal(w.KR, 0xAAAAu);
}

static void test_usart(void **state)
{
    (void)state;
    assert_int_equal(ss_usart_brr(84000000u, 115200u), 729u); /* 729.17 */
    assert_int_equal(ss_usart_brr(16000000u, 115200u), 139u); /* 138.89 */
    ss_usart_t u;
    memset(&u, 0, sizeof u);
    u.SR = SS_USART_SR_TXE;
    ss_usart_init(&u, 16000000u, 115200u);
    assert_int_equal(u.BRR, 139u);
    assert_int_equal(u.CR1, SS_USART_CR1_UE | SS_USART_CR1_TE);
    ss_usart_write(&u, "ok", 5u);
    assert_int_equal(u.DR, 'k');
    u.SR = 0u; /* TXE never set: the write still returns (bounded wait) */
    ss_usart_write(&u, "xy", 5u);
    assert_int_equal(u.DR, 'y');
}

/* ---- faults, text ---- */

static void test_fault_record(void **state)
{
    (void)state;
    ss_scb_t scb;
    ss_fault_record_t rec, out;
    memset(&scb, 0, sizeof scb);
    memset(&rec, 0, sizeof rec);
    scb.CFSR = 0x00008200u; /* PRECISERR | BFARVALID */
    scb.BFAR = 0x1234u;
    const uint32_t frame[8] = {0, 1, 2, 3, 12, 0x08000abcu, 0x08000123u, 0x01000000u};
    assert_false(ss_fault_take(&rec, &out)); /* zeroed RAM is not a record */
    ss_fault_capture(&rec, frame, SS_FAULT_BUS, &scb);
    assert_true(ss_fault_take(&rec, &out));
    assert_int_equal(out.pc, 0x08000123u);
    assert_int_equal(out.lr, 0x08000abcu);
    assert_int_equal(out.xpsr, 0x01000000u);
    assert_false(ss_fault_take(&rec, &out)); /* taken once */
    char line[160];
    ss_fault_describe(&out, line, sizeof line);
    assert_string_equal(line, "fault: bus pc=0x08000123 lr=0x08000abc cfsr=0x00008200 "
                              "hfsr=0x00000000 bfar=0x00001234");
    ss_fault_capture(&rec, frame, SS_FAULT_USAGE, &scb);
    rec.pc ^= 4u; /* a bit flipped since: checksum fails */
    assert_false(ss_fault_take(&rec, &out));
    assert_true(ss_fault_is_semihost_bkpt(1u << 31, 0xBEABu));
    assert_false(ss_fault_is_semihost_bkpt(0u, 0xBEABu));
    assert_false(ss_fault_is_semihost_bkpt(1u << 31, 0xBE00u));
}

static void test_text(void **state)
{
    (void)state;
    char buf[32];
    ss_text_t t;
    ss_text_init(&t, buf, sizeof buf);
    ss_text_u32(&t, 0u);
    ss_text_str(&t, " ");
    ss_text_u32(&t, 4294967295u);
    ss_text_str(&t, " ");
    ss_text_hex(&t, 0xDEADBEEFu);
    assert_string_equal(buf, "0 4294967295 0xdeadbeef");
    char small[5];
    ss_text_init(&t, small, sizeof small);
    ss_text_str(&t, "abcdefg");
    assert_string_equal(small, "abcd");
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_pll_factors_8mhz_crystal),
        cmocka_unit_test(test_pll_factors_25mhz_and_impossible),
        cmocka_unit_test(test_flash_latency_and_apb),
        cmocka_unit_test(test_clock_init_all_ready),
        cmocka_unit_test(test_clock_init_no_crystal_falls_back),
        cmocka_unit_test(test_clock_init_pll_timeout),
        cmocka_unit_test(test_bit_timing),
        cmocka_unit_test(test_filter_words),
        cmocka_unit_test(test_can_init_timeouts_and_registers),
        cmocka_unit_test(test_can_send_mailboxes),
        cmocka_unit_test(test_can_rx_ring),
        cmocka_unit_test(test_tim2),
        cmocka_unit_test(test_iwdg),
        cmocka_unit_test(test_usart),
        cmocka_unit_test(test_fault_record),
        cmocka_unit_test(test_text),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
