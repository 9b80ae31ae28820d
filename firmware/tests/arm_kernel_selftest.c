/* ARM self-test image (QEMU netduinoplus2, semihosting): the SMLAD kernel (ss_dense_q15) against
 * the portable C kernel on random layers of every shape class the DSP code has a branch for:
 * n_in a multiple of 8 or not (the pair tail), odd n_out (the single-row tail), word-aligned
 * weights (LDRD) and weights at an odd halfword (LDR). The golden vectors only cover the default
 * model's shapes and alignment. Prints "kernel selftest: N layers, M mismatches" and exits 0
 * when M is 0. Run by tests/firmware/test_mlp_kernels_arm.py. */
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "semihost.h"
#include "ss_mlp.h"

#define N_LAYERS 400u

static _Alignas(4) int16_t s_w[SS_MLP_MAX_WIDTH * SS_MLP_MAX_WIDTH + 2u];
static int32_t s_b[SS_MLP_MAX_WIDTH];
static _Alignas(4) int16_t s_x[SS_MLP_MAX_WIDTH];
static int16_t s_y_dsp[SS_MLP_MAX_WIDTH], s_y_ref[SS_MLP_MAX_WIDTH];

static uint32_t s_lcg = 20261214u;
static uint32_t lcg(void)
{
    s_lcg = s_lcg * 1664525u + 1013904223u;
    return s_lcg >> 8;
}

static void put_u32(char *buf, uint32_t v)
{
    char tmp[11];
    unsigned n = 0;
    do {
        tmp[n++] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v != 0u);
    while (n > 0u) {
        *buf++ = tmp[--n];
    }
    *buf = '\0';
}

int main(void)
{
    uint32_t mismatches = 0;
    for (uint32_t t = 0; t < N_LAYERS; t++) {
        const uint16_t n_in = (uint16_t)(2u + 2u * (lcg() % (SS_MLP_MAX_WIDTH / 2u)));
        const uint16_t n_out = (uint16_t)(1u + lcg() % SS_MLP_MAX_WIDTH);
        int16_t *w = s_w + (t & 1u); /* odd t: weights at an odd halfword */
        /* |w| <= 511 keeps every row inside the no-overflow bound at width 64 */
        for (uint32_t i = 0; i < (uint32_t)n_in * n_out; i++) {
            w[i] = (int16_t)((int32_t)(lcg() % 1023u) - 511);
        }
        for (uint32_t o = 0; o < n_out; o++) {
            s_b[o] = (int32_t)(lcg() % 2000001u) - 1000000;
        }
        for (uint32_t i = 0; i < n_in; i++) {
            s_x[i] = (int16_t)(uint16_t)lcg();
        }
        const ss_dense_t layer = {n_in,
                                  n_out,
                                  w,
                                  s_b,
                                  (int32_t)(1u + lcg() % 0x7FFFFFFEu),
                                  (uint8_t)(24u + lcg() % 30u),
                                  (uint8_t)(lcg() & 1u)};
        const uint32_t sat_dsp = ss_dense_q15(&layer, s_x, s_y_dsp);
        const uint32_t sat_ref = ss_dense_q15_portable(&layer, s_x, s_y_ref);
        if (sat_dsp != sat_ref || memcmp(s_y_dsp, s_y_ref, n_out * sizeof s_y_dsp[0]) != 0) {
            mismatches++;
        }
    }
    char num[12];
    ss_sh_write0("kernel selftest: ");
    put_u32(num, N_LAYERS);
    ss_sh_write0(num);
    ss_sh_write0(" layers, ");
    put_u32(num, mismatches);
    ss_sh_write0(num);
#if defined(__ARM_FEATURE_DSP) && !defined(SS_MLP_PORTABLE)
    ss_sh_write0(" mismatches (SMLAD kernel)\n");
#else
    ss_sh_write0(" mismatches (portable kernel only)\n");
#endif
    ss_sh_exit(mismatches == 0u);
}
