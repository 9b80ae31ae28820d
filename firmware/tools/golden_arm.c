/* golden_arm.c: the golden-vector runner as an STM32F405 image under QEMU. Its command line
 * (QEMU -append "IN OUT", read over semihosting) names the input and output files on the host;
 * records as in golden.h. Exits QEMU with status 0 when every line was valid. */
#include <string.h>

#include "fault.h"
#include "golden.h"
#include "semihost.h"

#define CHUNK          2048u
#define SS_SH_MODE_RPB 3u /* fopen "r+b": QEMU 7.2 opens "ab" without O_APPEND, so seek */

typedef struct {
    int32_t in, out;
    char rbuf[CHUNK];
    uint32_t rpos, rlen;
    bool eof;
    char wbuf[CHUNK];
    uint32_t wlen;
} arm_io_t;

static bool next_char(arm_io_t *a, char *c)
{
    if (a->rpos == a->rlen) {
        if (a->eof) {
            return false;
        }
        a->rlen = ss_sh_read(a->in, a->rbuf, CHUNK);
        a->rpos = 0u;
        if (a->rlen == 0u) {
            a->eof = true;
            return false;
        }
    }
    *c = a->rbuf[a->rpos++];
    return true;
}

static bool arm_read_line(void *ctx, char *buf, uint32_t cap, bool *too_long)
{
    arm_io_t *a = ctx;
    uint32_t n = 0u;
    char c;
    bool any = false;
    while (next_char(a, &c)) {
        any = true;
        if (c == '\n') {
            break;
        }
        if (n + 1u < cap) {
            buf[n++] = c;
        } else {
            *too_long = true;
        }
    }
    buf[n] = '\0';
    return any;
}

static void flush(arm_io_t *a)
{
    if (a->wlen != 0u) {
        (void)ss_sh_write(a->out, a->wbuf, a->wlen);
        a->wlen = 0u;
    }
}

static void arm_write(void *ctx, const char *s)
{
    arm_io_t *a = ctx;
    size_t n = strlen(s);
    if (a->wlen + n > CHUNK) {
        flush(a);
    }
    memcpy(a->wbuf + a->wlen, s, n);
    a->wlen += (uint32_t)n;
}

/* K records: faults on purpose, each in its own function so a test can check the stacked PC. */
__attribute__((noinline)) void ss_golden_crash_udf(void);
__attribute__((noinline)) void ss_golden_crash_udf(void)
{
    __asm volatile("udf #7");
}

__attribute__((noinline)) uint32_t ss_golden_crash_read(void);
__attribute__((noinline)) uint32_t ss_golden_crash_read(void)
{
    return *(const volatile uint32_t *)0x1FFF7A10u; /* not mapped in QEMU's netduinoplus2 */
}

static void arm_crash(void *ctx, int kind)
{
    flush(ctx); /* the lines so far reach the file before the reset */
    if (kind == 1) {
        ss_golden_crash_udf();
    } else {
        (void)ss_golden_crash_read();
    }
}

/* The n-th space-separated word of the command line (0: the image name). */
static bool word(char *cmdline, uint32_t n, char **out)
{
    char *p = cmdline;
    for (uint32_t i = 0u;; i++) {
        while (*p == ' ') {
            p++;
        }
        if (*p == '\0') {
            return false;
        }
        char *start = p;
        while (*p != ' ' && *p != '\0') {
            p++;
        }
        if (i == n) {
            *p = '\0';
            *out = start;
            return true;
        }
    }
}

int main(void)
{
    static arm_io_t a;
    static char cmdline[256];
    char *in_path, *out_path;
    if (ss_sh_cmdline(cmdline, sizeof cmdline) == 0u) {
        ss_sh_write0("slipsense_golden: error: no semihosting command line\n");
        ss_sh_exit(0);
    }
    /* Split out_path first: word() terminates the word it returns. */
    char copy[256];
    memcpy(copy, cmdline, sizeof copy);
    if (!word(cmdline, 1u, &in_path) || !word(copy, 2u, &out_path)) {
        ss_sh_write0("slipsense_golden: error: usage: -append \"IN OUT\"\n");
        ss_sh_exit(0);
    }
    ss_fault_record_t rec;
    if (ss_fault_take(&ss_fault_noinit, &rec)) {
        /* Restarted by the fault handler: report the record after the lines already written. */
        char line[160];
        ss_fault_describe(&rec, line, sizeof line);
        a.out = ss_sh_open(out_path, SS_SH_MODE_RPB);
        int32_t end = ss_sh_flen(a.out);
        (void)ss_sh_seek(a.out, end > 0 ? (uint32_t)end : 0u);
        (void)ss_sh_write(a.out, line, (uint32_t)strlen(line));
        (void)ss_sh_write(a.out, "\n", 1u);
        ss_sh_close(a.out);
        ss_sh_exit(0); /* a run that faulted fails */
    }
    a.in = ss_sh_open(in_path, SS_SH_MODE_RB);
    a.out = ss_sh_open(out_path, SS_SH_MODE_WB);
    if (a.in < 0 || a.out < 0) {
        ss_sh_write0("slipsense_golden: error: cannot open the input or output file\n");
        ss_sh_exit(0);
    }
    ss_golden_io_t io = {arm_read_line, arm_write, arm_crash, &a};
    int rc = ss_golden_run(&io);
    flush(&a);
    ss_sh_close(a.in);
    ss_sh_close(a.out);
    ss_sh_exit(rc == 0);
}
