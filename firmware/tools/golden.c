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

/* The next field as an integer in [lo, hi]; NULL after writing the error line naming it. */
static const char *next_field(run_t *r, const char *p, const char *name, int64_t lo, int64_t hi,
                              int64_t *out)
{
    const char *err = "";
    p = parse_int(p, lo, hi, out, &err);
    if (p == NULL) {
        (void)fail(r, name, err);
    }
    return p;
}

/* "t_us closed", the fields of E and X records. Nonzero: the error line is written. */
static int parse_edge_fields(run_t *r, const char *p, const char *kind, int64_t *t_us,
                             int64_t *closed)
{
    if ((p = next_field(r, p, "t_us", 0, UINT32_MAX, t_us)) == NULL ||
        (p = next_field(r, p, "closed", 0, 1, closed)) == NULL) {
        return 1;
    }
    return at_end(p) ? 0 : fail(r, kind, "more than 2 fields");
}

/* "now_us", the field of P and T records. Nonzero: the error line is written. */
static int parse_now_field(run_t *r, const char *p, const char *kind, int64_t *now_us)
{
    if ((p = next_field(r, p, "now_us", 0, UINT32_MAX, now_us)) == NULL) {
        return 1;
    }
    return at_end(p) ? 0 : fail(r, kind, "more than 1 field");
}

/* The four network outputs and the status bits of an estimate. */
static void out_estimate(run_t *r, const int32_t out[4], uint8_t status)
{
    for (uint32_t k = 0u; k < 4u; k++) {
        out_i64(r, out[k]);
    }
    out_i64(r, status);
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

/* 'S boot_id' */
static int app_start(run_t *r, const char *p)
{
    int64_t boot_id;
    if ((p = next_field(r, p, "boot_id", 0, 255, &boot_id)) == NULL) {
        return 1;
    }
    if (!at_end(p)) {
        return fail(r, "S", "more than 1 field");
    }
    ss_app_config_t cfg;
    ss_app_config_defaults(&cfg);
    cfg.send = sink_send;
    cfg.send_ctx = &s_sink;
    cfg.boot_id = (uint8_t)boot_id;
#ifdef SS_MODEL_DEFAULT_BIAS_FLOOR_US
    cfg.timing_bias_floor_us = SS_MODEL_DEFAULT_BIAS_FLOOR_US; /* as the node's */
#endif
    s_app_started = true;
    out_str(r, "S");
    out_i64(r, ss_app_init(&s_app, &ss_model_default, &cfg) ? 1 : 0);
    flush_line(r);
    return 0;
}

/* 'X t_us closed' */
static int app_edge(run_t *r, const char *p)
{
    int64_t t_us, closed;
    if (parse_edge_fields(r, p, "X", &t_us, &closed) != 0) {
        return 1;
    }
    out_str(r, "X");
    out_i64(r, ss_app_on_edge(&s_app, (uint32_t)t_us, closed != 0) ? 1 : 0);
    flush_line(r);
    return 0;
}

/* 'T now_us': the frames the poll sent come first, then their count. */
static int app_poll(run_t *r, const char *p)
{
    int64_t now_us;
    if (parse_now_field(r, p, "T", &now_us) != 0) {
        return 1;
    }
    ss_app_poll(&s_app, (uint32_t)now_us);
    out_str(r, "T");
    out_i64(r, s_sink.frames);
    flush_line(r);
    return 0;
}

/* 'R id len b0 .. b(len-1)' */
static int app_can_rx(run_t *r, const char *p)
{
    static const char *const names[8] = {"b0", "b1", "b2", "b3", "b4", "b5", "b6", "b7"};
    int64_t id, len;
    ss_can_frame_t f;
    memset(&f, 0, sizeof f);
    if ((p = next_field(r, p, "id", 0, 0x7FF, &id)) == NULL ||
        (p = next_field(r, p, "len", 0, 8, &len)) == NULL) {
        return 1;
    }
    f.id = (uint32_t)id;
    f.len = (uint8_t)len;
    for (int64_t i = 0; i < len; i++) {
        int64_t v;
        if ((p = next_field(r, p, names[i], 0, 255, &v)) == NULL) {
            return 1;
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
    flush_line(r);
    return 0;
}

/* S, X, T and R: the whole application, its frames printed as it sends them. */
static int run_app(run_t *r, char kind, const char *p)
{
    s_sink.run = r;
    s_sink.frames = 0u;
    if (kind != 'S' && !s_app_started) {
        return fail(r, "record", "application record before S");
    }
    switch (kind) {
    case 'S': return app_start(r, p);
    case 'X': return app_edge(r, p);
    case 'T': return app_poll(r, p);
    default: return app_can_rx(r, p); /* 'R' */
    }
}

/* n int32 raw inputs named r0, r1, ..; NULL (the error line written) on a bad one. */
static const char *read_raw(run_t *r, const char *p, uint32_t n, int32_t raw[])
{
    static const char *const names[SS_MLP_PAIR_INPUTS] = {"r0", "r1", "r2", "r3", "r4", "r5",
                                                          "r6", "r7", "r8", "r9", "r10"};
    for (uint32_t k = 0u; k < n && p != NULL; k++) {
        int64_t v;
        if ((p = next_field(r, p, names[k], INT32_MIN, INT32_MAX, &v)) != NULL) {
            raw[k] = (int32_t)v;
        }
    }
    return p;
}

/* 'M r0 .. r6' */
static int run_mlp(run_t *r, const char *p)
{
    int32_t raw[7];
    if ((p = read_raw(r, p, 7u, raw)) == NULL) {
        return 1;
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
        out_estimate(r, out, status);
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
    const int64_t run_limit = (int64_t)1 << 40;
    int64_t run;
    int32_t raw[7];
    if ((p = next_field(r, p, "run", -run_limit, run_limit, &run)) == NULL ||
        (p = read_raw(r, p, 7u, raw)) == NULL) {
        return 1;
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
        (void)ss_selfcal_observe(&s_cal, &ss_model_default, raw, out, true);
        out_estimate(r, out, status);
        out_i64(r, ss_selfcal_bias_us(&s_cal));
    }
    flush_line(r);
    return 0;
}

/* 'N r0..r10': the linked model's switch-noise network on 11 raw inputs (ss_innovation.h). */
static int run_noise(run_t *r, const char *p)
{
    int32_t raw[SS_MLP_PAIR_INPUTS];
    if ((p = read_raw(r, p, SS_MLP_PAIR_INPUTS, raw)) == NULL) {
        return 1;
    }
    if (!at_end(p)) {
        return fail(r, "N", "more than 11 fields");
    }
    if (ss_model_default.noise_net == NULL) {
        return fail(r, "N", "the linked model has no switch-noise network");
    }
    int32_t residual = 0;
    uint8_t status = 0u;
    out_str(r, "N");
    if (ss_mlp_infer_network(ss_model_default.noise_net, raw, &residual, &status) != 0) {
        out_str(r, " error");
    } else {
        out_i64(r, residual);
        out_i64(r, status);
    }
    flush_line(r);
    return 0;
}

/* C, E and P: the contact-timing state machine on its own. */
static ss_contact_t s_contact;

/* 'C debounce_us stuck_us' */
static int run_contact_config(run_t *r, const char *p)
{
    int64_t debounce_us, stuck_us;
    if ((p = next_field(r, p, "debounce_us", 0, UINT32_MAX, &debounce_us)) == NULL ||
        (p = next_field(r, p, "stuck_us", 0, INT32_MAX, &stuck_us)) == NULL) {
        return 1;
    }
    if (!at_end(p)) {
        return fail(r, "C", "more than 2 fields");
    }
    ss_contact_init(&s_contact, (uint32_t)debounce_us, (uint32_t)stuck_us);
    out_str(r, "C");
    out_i64(r, debounce_us);
    out_i64(r, stuck_us);
    flush_line(r);
    return 0;
}

/* 'E t_us closed' */
static int run_contact_edge(run_t *r, const char *p)
{
    int64_t t_us, closed;
    if (parse_edge_fields(r, p, "E", &t_us, &closed) != 0) {
        return 1;
    }
    ss_stride_t s;
    ss_contact_event_t ev = ss_contact_on_edge(&s_contact, (uint32_t)t_us, closed != 0, &s);
    out_str(r, "E");
    out_i64(r, (int64_t)ev);
    if (ev == SS_CONTACT_STRIDE) {
        out_i64(r, s.t_flight_us);
        out_i64(r, s.t_stance_us);
        out_i64(r, s.t_td_us);
        out_i64(r, s.t_lo_us);
        out_i64(r, s.index);
        out_i64(r, s.flags);
    }
    flush_line(r);
    return 0;
}

/* 'P now_us' */
static int run_contact_poll(run_t *r, const char *p)
{
    int64_t now_us;
    if (parse_now_field(r, p, "P", &now_us) != 0) {
        return 1;
    }
    ss_contact_poll(&s_contact, (uint32_t)now_us);
    out_str(r, "P");
    out_i64(r, ss_contact_is_stuck(&s_contact) ? 1 : 0);
    out_i64(r, s_contact.stuck_events);
    out_i64(r, s_contact.debounce_rejects);
    out_i64(r, s_contact.missing_edges);
    flush_line(r);
    return 0;
}

/* 'I' */
static int run_model_info(run_t *r, const char *p)
{
    if (!at_end(p)) {
        return fail(r, "I", "takes no fields");
    }
    out_str(r, "I");
    out_i64(r, ss_model_default.model_id);
    out_i64(r, ss_model_default.n_inputs);
    out_i64(r, ss_model_default.n_layers);
    out_i64(r, ss_mlp_macs(&ss_model_default));
    out_i64(r, ss_model_default.check != NULL ? ss_model_default.check->n_layers : 0);
    flush_line(r);
    return 0;
}

/* 'K kind': returns only where the crash did not happen. */
static int run_crash(run_t *r, const char *p)
{
    int64_t kind;
    if ((p = next_field(r, p, "kind", 1, 2, &kind)) == NULL) {
        return 1;
    }
    if (r->io->crash == NULL) {
        return fail(r, "K", "crash records run on the target only");
    }
    r->io->crash(r->io->ctx, (int)kind);
    return fail(r, "K", "the crash did not happen");
}

/* One record, its kind letter already read. Nonzero: the run stops (the error line is written). */
static int run_record(run_t *r, char kind, const char *p)
{
    switch (kind) {
    case 'M': return run_mlp(r, p);
    case 'B': return run_selfcal(r, p);
    case 'N': return run_noise(r, p);
    case 'C': return run_contact_config(r, p);
    case 'E': return run_contact_edge(r, p);
    case 'P': return run_contact_poll(r, p);
    case 'I': return run_model_info(r, p);
    case 'K': return run_crash(r, p);
    case 'S':
    case 'X':
    case 'T':
    case 'R': return run_app(r, kind, p);
    default: return fail(r, "record", "unknown kind (want M, B, N, C, E, P, I, S, X, T, R or K)");
    }
}

int ss_golden_run(const ss_golden_io_t *io)
{
    char line[LINE_CAP];
    bool too_long = false;
    run_t r = {io, 0u, {0}, 0u};
    uint32_t records = 0u;
    s_app_started = false;
    s_cal_started = false;
    ss_contact_init(&s_contact, 5000u, 2000000u);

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
        records++;
        if (run_record(&r, p[0], p + 1) != 0) {
            return 1;
        }
    }
    out_str(&r, "END records");
    out_i64(&r, records);
    flush_line(&r);
    return 0;
}
