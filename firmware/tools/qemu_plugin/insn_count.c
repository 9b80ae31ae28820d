/* insn_count.c: QEMU TCG plugin counting guest instructions executed inside address ranges.
 *
 *   qemu-system-arm ... -plugin libinsn_count.so,range0=NAME:LO:HI[,range1=...][,profile=on]
 *                                                   [,out=FILE]
 *
 * LO and HI are guest addresses (hex with 0x, or decimal), HI exclusive, e.g. a function's
 * [value, value + size) from `arm-none-eabi-nm -S` with the Thumb bit cleared. For each range it
 * reports the instructions executed in it and how often its first instruction ran (calls, when
 * the range is a function); it also reports the total over the whole run. An instruction inside
 * several ranges counts in the first one only. Counting is inline (a
 * 64-bit add per instruction at translation time), so it does not change what the guest does.
 * With profile=on it also counts every instruction address inside the ranges on its own and
 * reports "insn ADDR N" lines (ADDR in hex), which is how the benchmark finds a kernel's hot loop.
 * Output: one line per range "range NAME insns N calls C", then the insn lines, then
 * "total insns N", to FILE when given, else through QEMU's log (stderr).
 */
#include <errno.h>
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ss_qemu_plugin_api.h"

QEMU_PLUGIN_EXPORT int qemu_plugin_version = QEMU_PLUGIN_VERSION;

#define MAX_RANGES 64

typedef struct {
    char name[64];
    uint64_t lo, hi;
    uint64_t insns;
    uint64_t calls;
} range_t;

#define PROFILE_SLOTS 8192 /* power of two; distinct instruction addresses in the ranges */

typedef struct {
    uint64_t addr; /* 0: free slot */
    uint64_t count;
} slot_t;

static range_t ranges[MAX_RANGES];
static int n_ranges;
static int profile;
static slot_t slots[PROFILE_SLOTS];
static int profile_full;

/* The counter of one instruction address (open addressing); NULL when the table is full. */
static uint64_t *profile_counter(uint64_t pc)
{
    uint64_t key = pc | 1u; /* Thumb addresses are even: bit 0 marks a used slot */
    for (uint64_t i = 0; i < PROFILE_SLOTS; i++) {
        slot_t *s = &slots[(pc / 2u + i) & (PROFILE_SLOTS - 1u)];
        if (s->addr == key || s->addr == 0u) {
            s->addr = key;
            return &s->count;
        }
    }
    profile_full = 1;
    return NULL;
}
static uint64_t total_insns;
static char out_path[512];

static void on_tb_translate(qemu_plugin_id_t id, struct qemu_plugin_tb *tb)
{
    (void)id;
    size_t n = qemu_plugin_tb_n_insns(tb);
    qemu_plugin_register_vcpu_tb_exec_inline(tb, QEMU_PLUGIN_INLINE_ADD_U64, &total_insns, n);
    for (size_t i = 0; i < n; i++) {
        struct qemu_plugin_insn *insn = qemu_plugin_tb_get_insn(tb, i);
        uint64_t pc = qemu_plugin_insn_vaddr(insn);
        for (int r = 0; r < n_ranges; r++) {
            if (pc >= ranges[r].lo && pc < ranges[r].hi) {
                qemu_plugin_register_vcpu_insn_exec_inline(insn, QEMU_PLUGIN_INLINE_ADD_U64,
                                                           &ranges[r].insns, 1);
                if (pc == ranges[r].lo) {
                    qemu_plugin_register_vcpu_insn_exec_inline(insn, QEMU_PLUGIN_INLINE_ADD_U64,
                                                               &ranges[r].calls, 1);
                }
                uint64_t *c = profile ? profile_counter(pc) : NULL;
                if (c != NULL) {
                    qemu_plugin_register_vcpu_insn_exec_inline(insn, QEMU_PLUGIN_INLINE_ADD_U64, c,
                                                               1);
                }
                break; /* overlapping ranges: the first one counts it */
            }
        }
    }
}

static void report(qemu_plugin_id_t id, void *userdata)
{
    (void)id;
    (void)userdata;
    char line[768];
    FILE *f = out_path[0] != '\0' ? fopen(out_path, "w") : NULL;
    if (out_path[0] != '\0' && f == NULL) {
        snprintf(line, sizeof line, "insn_count: cannot write %s: %s\n", out_path, strerror(errno));
        qemu_plugin_outs(line);
    }
    int n_lines = n_ranges + PROFILE_SLOTS + 2;
    for (int k = 0; k < n_lines; k++) {
        if (k < n_ranges) {
            snprintf(line, sizeof line, "range %s insns %" PRIu64 " calls %" PRIu64 "\n",
                     ranges[k].name, ranges[k].insns, ranges[k].calls);
        } else if (k < n_ranges + PROFILE_SLOTS) {
            const slot_t *s = &slots[k - n_ranges];
            if (s->addr == 0u) {
                continue;
            }
            snprintf(line, sizeof line, "insn %" PRIx64 " %" PRIu64 "\n", s->addr & ~(uint64_t)1,
                     s->count);
        } else if (k == n_lines - 2) {
            if (!profile_full) {
                continue;
            }
            snprintf(line, sizeof line, "profile incomplete: more than %d addresses\n",
                     PROFILE_SLOTS);
        } else {
            snprintf(line, sizeof line, "total insns %" PRIu64 "\n", total_insns);
        }
        if (f != NULL) {
            fputs(line, f);
        } else {
            qemu_plugin_outs(line);
        }
    }
    if (f != NULL) {
        fclose(f);
    }
}

static int parse_u64(const char *s, uint64_t *out)
{
    char *end;
    errno = 0;
    unsigned long long v = strtoull(s, &end, 0);
    if (errno != 0 || end == s || *end != '\0') {
        return -1;
    }
    *out = v;
    return 0;
}

/* "NAME:LO:HI" */
static int parse_range(const char *spec, range_t *r)
{
    char buf[256];
    if (strlen(spec) >= sizeof buf) {
        return -1;
    }
    strcpy(buf, spec);
    char *c1 = strchr(buf, ':');
    char *c2 = c1 != NULL ? strchr(c1 + 1, ':') : NULL;
    if (c1 == NULL || c2 == NULL || c1 == buf || (size_t)(c1 - buf) >= sizeof r->name) {
        return -1;
    }
    *c1 = '\0';
    *c2 = '\0';
    memset(r, 0, sizeof *r);
    strcpy(r->name, buf);
    if (parse_u64(c1 + 1, &r->lo) != 0 || parse_u64(c2 + 1, &r->hi) != 0 || r->hi <= r->lo) {
        return -1;
    }
    return 0;
}

QEMU_PLUGIN_EXPORT int qemu_plugin_install(qemu_plugin_id_t id, const qemu_info_t *info, int argc,
                                           char **argv)
{
    (void)info;
    char msg[320];
    for (int i = 0; i < argc; i++) {
        const char *eq = strchr(argv[i], '=');
        if (eq != NULL && strncmp(argv[i], "range", 5) == 0) {
            if (n_ranges == MAX_RANGES || parse_range(eq + 1, &ranges[n_ranges]) != 0) {
                snprintf(msg, sizeof msg,
                         "insn_count: bad argument '%s' (want rangeN=NAME:LO:HI, LO < HI, at most "
                         "%d ranges)\n",
                         argv[i], MAX_RANGES);
                fputs(msg, stderr); /* QEMU's log is not open yet at install time */
                return -1;
            }
            n_ranges++;
        } else if (strcmp(argv[i], "profile=on") == 0) {
            profile = 1;
        } else if (eq != NULL && strncmp(argv[i], "out=", 4) == 0 &&
                   strlen(eq + 1) < sizeof out_path) {
            strcpy(out_path, eq + 1);
        } else {
            snprintf(msg, sizeof msg,
                     "insn_count: unknown argument '%s' "
                     "(rangeN=NAME:LO:HI, profile=on, out=FILE)\n",
                     argv[i]);
            fputs(msg, stderr);
            return -1;
        }
    }
    qemu_plugin_register_vcpu_tb_trans_cb(id, on_tb_translate);
    qemu_plugin_register_atexit_cb(id, report, NULL);
    return 0;
}
