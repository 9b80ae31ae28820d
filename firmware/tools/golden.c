/* golden.c: see golden.h. Parsing and formatting by hand (no sscanf/printf) so the ARM image and
 * the host binary run exactly the same code. */
#include "golden.h"

#include <string.h>

#include "model_default.h"
#include "ss_app.h"
#include "ss_contact.h"
#include "ss_mlp.h"
#include "ss_selfcal.h"

#define LINE_CAP 256u

typedef struct {
    const ss_golden_io_t *io;
    uint32_t line_no;
    char out[160];
    uint32_t out_len;
} run_t;

static void out_str(run_t *r, const char *s)
{
    size_t n = strlen(s);
    if (r->out_len + n < sizeof r->out) {
        memcpy(r->out + r->out_len, s, n + 1u);
        r->out_len += (uint32_t)n;
    }
}

static void out_i64(run_t *r, int64_t v)
{
    char buf[24];
    uint32_t n = 0u;
    uint64_t m = v < 0 ? (uint64_t)(-(v + 1)) + 1u : (uint64_t)v;
    do {
        buf[sizeof buf - 2u - n] = (char)('0' + (int)(m % 10u));
        n++;
        m /= 10u;
    } while (m != 0u);
    if (v < 0) {
        buf[sizeof buf - 2u - n] = '-';
        n++;
    }
    buf[sizeof buf - 1u] = '\0';
    out_str(r, " ");
    out_str(r, &buf[sizeof buf - 1u - n]);
}

static void flush_line(run_t *r)
{
    out_str(r, "\n");
    r->io->write(r->io->ctx, r->out);
    r->out_len = 0u;
    r->out[0] = '\0';
}

static int fail(run_t *r, const char *field, const char *why)
{
    r->out_len = 0u;
    r->out[0] = '\0';
    out_str(r, "ERROR line");
    out_i64(r, r->line_no);
    out_str(r, ": ");
    out_str(r, field);
    out_str(r, ": ");
    out_str(r, why);
    flush_line(r);
    return 1;
}

/* Next space-separated token as an integer in [lo, hi]. */
static const char *parse_int(const char *p, int64_t lo, int64_t hi, int64_t *out, const char **err)
{
    while (*p == ' ' || *p == '\t' || *p == '\r') {
        p++;
    }
    if (*p == '\0') {
        *err = "missing";
        return NULL;
    }
    bool neg = false;
    if (*p == '-' || *p == '+') {
        neg = *p == '-';
        p++;
    }
    if (*p < '0' || *p > '9') {
        *err = "not an integer";
        return NULL;
    }
    uint64_t v = 0u;
    while (*p >= '0' && *p <= '9') {
        v = v * 10u + (uint64_t)(*p - '0');
        if (v > (uint64_t)1 << 40) {
            *err = "out of range";
            return NULL;
        }
        p++;
    }
    if (*p != '\0' && *p != ' ' && *p != '\t' && *p != '\r') {
        *err = "not an integer";
        return NULL;
    }
    int64_t s = neg ? -(int64_t)v : (int64_t)v;
    if (s < lo || s > hi) {
        *err = "out of range";
        return NULL;
    }
    *out = s;
    return p;
}

static bool at_end(const char *p)
{
    while (*p == ' ' || *p == '\t' || *p == '\r') {
        p++;
    }
    return *p == '\0';
}

/* The application's CAN send: print each frame at once, as the record's output. */
typedef struct {
    run_t *run;
    uint32_t frames;
} app_sink_t;

static bool sink_send(void *ctx, const ss_can_frame_t *f)
{
    app_sink_t *k = ctx;
    out_str(k->run, "F");
    out_i64(k->run, f->id);
    out_i64(k->run, f->len);
    for (uint32_t i = 0u; i < f->len && i < 8u; i++) {
        out_i64(k->run, f->data[i]);
    }
    flush_line(k->run);
    k->frames++;
    return true;
}

static ss_app_t s_app;
static app_sink_t s_sink;
static bool s_app_started;

static int run_app(run_t *r, char kind, const char *p)
{
    int64_t a, b;
    const char *err = "";
    s_sink.run = r;
    s_sink.frames = 0u;
    if (kind != 'S' && !s_app_started) {
        return fail(r, "record", "application record before S");
    }
    switch (kind) {
    case 'S': {
        if ((p = parse_int(p, 0, 255, &a, &err)) == NULL) {
            return fail(r, "boot_id", err);
        }
        if (!at_end(p)) {
            return fail(r, "S", "more than 1 field");
        }
        ss_app_config_t cfg;
        ss_app_config_defaults(&cfg);
        cfg.send = sink_send;
        cfg.send_ctx = &s_sink;
        cfg.boot_id = (uint8_t)a;
        s_app_started = true;
        out_str(r, "S");
        out_i64(r, ss_app_init(&s_app, &ss_model_default, &cfg) ? 1 : 0);
        break;
    }
    case 'X':
        if ((p = parse_int(p, 0, UINT32_MAX, &a, &err)) == NULL) {
            return fail(r, "t_us", err);
        }
        if ((p = parse_int(p, 0, 1, &b, &err)) == NULL) {
            return fail(r, "closed", err);
        }
        if (!at_end(p)) {
            return fail(r, "X", "more than 2 fields");
        }
        out_str(r, "X");
        out_i64(r, ss_app_on_edge(&s_app, (uint32_t)a, b != 0) ? 1 : 0);
        break;
    case 'T':
        if ((p = parse_int(p, 0, UINT32_MAX, &a, &err)) == NULL) {
            return fail(r, "now_us", err);
        }
        if (!at_end(p)) {
            return fail(r, "T", "more than 1 field");
        }
        ss_app_poll(&s_app, (uint32_t)a);
        out_str(r, "T");
        out_i64(r, s_sink.frames);
        break;
    default: { /* 'R' */
        static const char *const names[8] = {"b0", "b1", "b2", "b3", "b4", "b5", "b6", "b7"};
        ss_can_frame_t f;
        memset(&f, 0, sizeof f);
        if ((p = parse_int(p, 0, 0x7FF, &a, &err)) == NULL) {
            return fail(r, "id", err);
        }
        if ((p = parse_int(p, 0, 8, &b, &err)) == NULL) {
            return fail(r, "len", err);
        }
        f.id = (uint32_t)a;
        f.len = (uint8_t)b;
        for (int64_t i = 0; i < b; i++) {
            int64_t v;
            if ((p = parse_int(p, 0, 255, &v, &err)) == NULL) {
                return fail(r, names[i], err);
            }
            f.data[i] = (uint8_t)v;
        }
        if (!at_end(p)) {
            return fail(r, "R", "more data bytes than len");
        }
        ss_rx_result_t res = ss_app_on_can_rx(&s_app, &f);
        out_str(r, "R");
        out_i64(r, (int64_t)res);
        out_i64(r, s_sink.frames);
        break;
    }
    }
    flush_line(r);
    return 0;
}

static int run_mlp(run_t *r, const char *p)
{
    static const char *const names[7] = {"r0", "r1", "r2", "r3", "r4", "r5", "r6"};
    int32_t raw[7];
    for (uint32_t k = 0u; k < 7u; k++) {
        int64_t v;
        const char *err = "";
        p = parse_int(p, INT32_MIN, INT32_MAX, &v, &err);
        if (p == NULL) {
            return fail(r, names[k], err);
        }
        raw[k] = (int32_t)v;
    }
    if (!at_end(p)) {
        return fail(r, "M", "more than 7 fields");
    }
    int32_t out[4];
    uint8_t status = 0u;
    out_str(r, "M");
    if (ss_mlp_infer(&ss_model_default, raw, out, &status) != 0) {
        out_str(r, " error");
    } else {
        for (uint32_t k = 0u; k < 4u; k++) {
            out_i64(r, out[k]);
        }
        out_i64(r, status);
    }
    flush_line(r);
    return 0;
}

/* 'B run r0..r6': one stride of a run through the self-calibration (a new run id starts the
 * filter again from 0 us, learning): ss_selfcal_estimate, then ss_selfcal_observe. */
static ss_selfcal_t s_cal;
static int64_t s_cal_run;
static bool s_cal_started;

static int run_selfcal(run_t *r, const char *p)
{
    static const char *const names[8] = {"run", "r0", "r1", "r2", "r3", "r4", "r5", "r6"};
    int64_t run = 0;
    int32_t raw[7];
    for (uint32_t k = 0u; k < 8u; k++) {
        int64_t v;
        const char *err = "";
        p = parse_int(p, k == 0u ? -((int64_t)1 << 40) : INT32_MIN,
                      k == 0u ? ((int64_t)1 << 40) : INT32_MAX, &v, &err);
        if (p == NULL) {
            return fail(r, names[k], err);
        }
        if (k == 0u) {
            run = v;
        } else {
            raw[k - 1u] = (int32_t)v;
        }
    }
    if (!at_end(p)) {
        return fail(r, "B", "more than 8 fields");
    }
    if (!s_cal_started || run != s_cal_run) {
        ss_selfcal_init(&s_cal, &ss_model_default, 0, false);
        s_cal_started = true;
        s_cal_run = run;
    }
    int32_t out[4];
    uint8_t status = 0u;
    out_str(r, "B");
    if (ss_selfcal_estimate(&s_cal, &ss_model_default, raw, out, &status) != 0) {
        out_str(r, " error");
    } else {
        (void)ss_selfcal_observe(&s_cal, &ss_model_default, raw, true);
        for (uint32_t k = 0u; k < 4u; k++) {
            out_i64(r, out[k]);
        }
        out_i64(r, status);
        out_i64(r, ss_selfcal_bias_us(&s_cal));
    }
    flush_line(r);
    return 0;
}

int ss_golden_run(const ss_golden_io_t *io)
{
    static ss_contact_t contact;
    char line[LINE_CAP];
    bool too_long = false;
    run_t r = {io, 0u, {0}, 0u};
    s_app_started = false;
    s_cal_started = false;
    uint32_t records = 0u;
    ss_contact_init(&contact, 5000u, 2000000u);

    while (io->read_line(io->ctx, line, sizeof line, &too_long)) {
        r.line_no++;
        if (too_long) {
            return fail(&r, "line", "longer than 255 characters");
        }
        const char *p = line;
        while (*p == ' ' || *p == '\t') {
            p++;
        }
        if (*p == '\0' || *p == '#') {
            continue;
        }
        char kind = *p++;
        int64_t a, b;
        const char *err = "";
        records++;
        switch (kind) {
        case 'M':
            if (run_mlp(&r, p) != 0) {
                return 1;
            }
            break;
        case 'B':
            if (run_selfcal(&r, p) != 0) {
                return 1;
            }
            break;
        case 'C':
            if ((p = parse_int(p, 0, UINT32_MAX, &a, &err)) == NULL) {
                return fail(&r, "debounce_us", err);
            }
            if ((p = parse_int(p, 0, INT32_MAX, &b, &err)) == NULL) {
                return fail(&r, "stuck_us", err);
            }
            if (!at_end(p)) {
                return fail(&r, "C", "more than 2 fields");
            }
            ss_contact_init(&contact, (uint32_t)a, (uint32_t)b);
            out_str(&r, "C");
            out_i64(&r, a);
            out_i64(&r, b);
            flush_line(&r);
            break;
        case 'E': {
            if ((p = parse_int(p, 0, UINT32_MAX, &a, &err)) == NULL) {
                return fail(&r, "t_us", err);
            }
            if ((p = parse_int(p, 0, 1, &b, &err)) == NULL) {
                return fail(&r, "closed", err);
            }
            if (!at_end(p)) {
                return fail(&r, "E", "more than 2 fields");
            }
            ss_stride_t s;
            ss_contact_event_t ev = ss_contact_on_edge(&contact, (uint32_t)a, b != 0, &s);
            out_str(&r, "E");
            out_i64(&r, (int64_t)ev);
            if (ev == SS_CONTACT_STRIDE) {
                out_i64(&r, s.t_flight_us);
                out_i64(&r, s.t_stance_us);
                out_i64(&r, s.t_td_us);
                out_i64(&r, s.t_lo_us);
                out_i64(&r, s.index);
                out_i64(&r, s.flags);
            }
            flush_line(&r);
            break;
        }
        case 'P':
            if ((p = parse_int(p, 0, UINT32_MAX, &a, &err)) == NULL) {
                return fail(&r, "now_us", err);
            }
            if (!at_end(p)) {
                return fail(&r, "P", "more than 1 field");
            }
            ss_contact_poll(&contact, (uint32_t)a);
            out_str(&r, "P");
            out_i64(&r, ss_contact_is_stuck(&contact) ? 1 : 0);
            out_i64(&r, contact.stuck_events);
            out_i64(&r, contact.debounce_rejects);
            out_i64(&r, contact.missing_edges);
            flush_line(&r);
            break;
        case 'I':
            if (!at_end(p)) {
                return fail(&r, "I", "takes no fields");
            }
            out_str(&r, "I");
            out_i64(&r, ss_model_default.model_id);
            out_i64(&r, ss_model_default.n_inputs);
            out_i64(&r, ss_model_default.n_layers);
            out_i64(&r, ss_mlp_macs(&ss_model_default));
            out_i64(&r, ss_model_default.check != NULL ? ss_model_default.check->n_layers : 0);
            flush_line(&r);
            break;
        case 'K':
            if ((p = parse_int(p, 1, 2, &a, &err)) == NULL) {
                return fail(&r, "kind", err);
            }
            if (io->crash == NULL) {
                return fail(&r, "K", "crash records run on the target only");
            }
            io->crash(io->ctx, (int)a);
            return fail(&r, "K", "the crash did not happen");
        case 'S':
        case 'X':
        case 'T':
        case 'R':
            if (run_app(&r, kind, p) != 0) {
                return 1;
            }
            break;
        default: return fail(&r, "record", "unknown kind (want M, C, E, P, I, S, X, T, R or K)");
        }
    }
    out_str(&r, "END records");
    out_i64(&r, records);
    flush_line(&r);
    return 0;
}
