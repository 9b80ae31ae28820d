/* python-can udp_multicast wire format (see can_msgpack.h). */
#include "can_msgpack.h"

#include <stdbool.h>
#include <string.h>

/* ---- writer ----------------------------------------------------------------------------------- */

typedef struct {
    uint8_t *buf;
    size_t cap, pos;
    bool ok;
} mp_writer_t;

static void w_byte(mp_writer_t *w, uint8_t b)
{
    if (w->pos >= w->cap) {
        w->ok = false;
        return;
    }
    w->buf[w->pos++] = b;
}

static void w_be(mp_writer_t *w, uint64_t v, unsigned n_bytes)
{
    for (unsigned k = n_bytes; k-- > 0;) {
        w_byte(w, (uint8_t)(v >> (8u * k)));
    }
}

static void w_str(mp_writer_t *w, const char *s)
{
    size_t n = strlen(s); /* keys only: all shorter than 32, so fixstr */
    w_byte(w, (uint8_t)(0xA0u | (uint8_t)n));
    for (size_t k = 0; k < n; k++) {
        w_byte(w, (uint8_t)s[k]);
    }
}

static void w_bool(mp_writer_t *w, bool v)
{
    w_byte(w, v ? 0xC3u : 0xC2u);
}

static void w_uint(mp_writer_t *w, uint32_t v)
{
    if (v < 0x80u) {
        w_byte(w, (uint8_t)v);
    } else if (v <= 0xFFu) {
        w_byte(w, 0xCCu);
        w_be(w, v, 1);
    } else if (v <= 0xFFFFu) {
        w_byte(w, 0xCDu);
        w_be(w, v, 2);
    } else {
        w_byte(w, 0xCEu);
        w_be(w, v, 4);
    }
}

size_t ss_mp_pack_frame(const ss_can_frame_t *frame, double timestamp, uint8_t *buf, size_t cap)
{
    if (frame == NULL || buf == NULL || frame->len > 8u || frame->id > 0x7FFu) {
        return 0;
    }
    mp_writer_t w = {buf, cap, 0, true};
    uint64_t ts_bits;
    memcpy(&ts_bits, &timestamp, sizeof ts_bits); /* IEEE 754 binary64, as msgpack float 64 */
    w_byte(&w, 0x8Bu);                            /* fixmap, 11 pairs: pack_message's keys */
    w_str(&w, "timestamp");
    w_byte(&w, 0xCBu);
    w_be(&w, ts_bits, 8);
    w_str(&w, "arbitration_id");
    w_uint(&w, frame->id);
    w_str(&w, "is_extended_id");
    w_bool(&w, false);
    w_str(&w, "is_remote_frame");
    w_bool(&w, false);
    w_str(&w, "is_error_frame");
    w_bool(&w, false);
    w_str(&w, "channel");
    w_byte(&w, 0xC0u); /* nil */
    w_str(&w, "dlc");
    w_uint(&w, frame->len);
    w_str(&w, "data");
    w_byte(&w, 0xC4u); /* bin 8 */
    w_byte(&w, frame->len);
    for (unsigned k = 0; k < frame->len; k++) {
        w_byte(&w, frame->data[k]);
    }
    w_str(&w, "is_fd");
    w_bool(&w, false);
    w_str(&w, "bitrate_switch");
    w_bool(&w, false);
    w_str(&w, "error_state_indicator");
    w_bool(&w, false);
    return w.ok ? w.pos : 0;
}

/* ---- reader ----------------------------------------------------------------------------------- */

typedef enum { V_NIL, V_BOOL, V_INT, V_UINT_BIG, V_FLOAT, V_STR, V_BIN, V_OTHER } mp_kind_t;

typedef struct {
    mp_kind_t kind;
    int64_t i;          /* V_BOOL (0/1), V_INT */
    const uint8_t *ptr; /* V_STR, V_BIN */
    size_t len;
} mp_value_t;

typedef struct {
    const uint8_t *p;
    size_t n, pos;
} mp_reader_t;

#define MP_MAX_DEPTH 4

static bool r_be(mp_reader_t *r, unsigned n_bytes, uint64_t *out)
{
    if (r->n - r->pos < n_bytes) {
        return false;
    }
    uint64_t v = 0;
    for (unsigned k = 0; k < n_bytes; k++) {
        v = (v << 8) | r->p[r->pos++];
    }
    *out = v;
    return true;
}

static bool r_span(mp_reader_t *r, size_t len, mp_value_t *v, mp_kind_t kind)
{
    if (r->n - r->pos < len) {
        return false;
    }
    v->kind = kind;
    v->ptr = r->p + r->pos;
    v->len = len;
    r->pos += len;
    return true;
}

static bool r_value(mp_reader_t *r, mp_value_t *v, unsigned depth);

/* Skip n values (n_pairs * 2 for a map), used for containers the frame map never holds. */
static bool r_skip_n(mp_reader_t *r, uint64_t n, unsigned depth)
{
    if (depth >= MP_MAX_DEPTH) {
        return false;
    }
    mp_value_t ignored;
    for (uint64_t k = 0; k < n; k++) {
        if (!r_value(r, &ignored, depth + 1u)) {
            return false;
        }
    }
    return true;
}

/* uint 8, 16, 32, 64; above INT64_MAX it is kept apart (no frame field can hold it). */
static bool r_uint(mp_reader_t *r, unsigned n_bytes, mp_value_t *v)
{
    uint64_t u;
    if (!r_be(r, n_bytes, &u)) {
        return false;
    }
    v->kind = u > (uint64_t)INT64_MAX ? V_UINT_BIG : V_INT;
    v->i = u > (uint64_t)INT64_MAX ? 0 : (int64_t)u;
    return true;
}

/* int 8, 16, 32, 64: big-endian two's complement. */
static bool r_int(mp_reader_t *r, unsigned n_bytes, mp_value_t *v)
{
    uint64_t u;
    if (!r_be(r, n_bytes, &u)) {
        return false;
    }
    unsigned bits = 8u * n_bytes;
    if (bits < 64u && (u >> (bits - 1u)) != 0u) {
        u |= ~0ull << bits; /* sign-extend */
    }
    v->kind = V_INT;
    memcpy(&v->i, &u, sizeof v->i); /* two's complement reinterpretation */
    return true;
}

/* str, bin or ext: a length of n_bytes, then the bytes plus `extra` (ext's type byte). A length
 * past the buffer's end is refused before the size_t arithmetic. */
static bool r_sized_span(mp_reader_t *r, unsigned n_bytes, size_t extra, mp_value_t *v,
                         mp_kind_t kind)
{
    uint64_t len;
    if (!r_be(r, n_bytes, &len) || len + extra > r->n) {
        return false;
    }
    return r_span(r, (size_t)len + extra, v, kind);
}

/* array or map: a count of n_bytes, then count * values_per_item values, skipped. */
static bool r_skip_sized(mp_reader_t *r, unsigned n_bytes, unsigned values_per_item, unsigned depth)
{
    uint64_t count;
    return r_be(r, n_bytes, &count) && count <= r->n && r_skip_n(r, values_per_item * count, depth);
}

/* nil, bool, float, uint and int after their type byte t. */
static bool r_scalar(mp_reader_t *r, uint8_t t, mp_value_t *v)
{
    uint64_t ignored;
    switch (t) {
    case 0xC0u: v->kind = V_NIL; return true;
    case 0xC2u:
    case 0xC3u:
        v->kind = V_BOOL;
        v->i = t == 0xC3u;
        return true;
    case 0xCAu: v->kind = V_FLOAT; return r_be(r, 4, &ignored);
    case 0xCBu: v->kind = V_FLOAT; return r_be(r, 8, &ignored);
    case 0xCCu:
    case 0xCDu:
    case 0xCEu:
    case 0xCFu: return r_uint(r, 1u << (t - 0xCCu), v);
    case 0xD0u:
    case 0xD1u:
    case 0xD2u:
    case 0xD3u: return r_int(r, 1u << (t - 0xD0u), v);
    default: /* 0xC1 is never used */ return false;
    }
}

/* str, bin, ext, array and map with an explicit length after their type byte t. */
static bool r_sized(mp_reader_t *r, uint8_t t, mp_value_t *v, unsigned depth)
{
    switch (t) {
    case 0xD9u:
    case 0xDAu:
    case 0xDBu: return r_sized_span(r, 1u << (t - 0xD9u), 0u, v, V_STR);
    case 0xC4u:
    case 0xC5u:
    case 0xC6u: return r_sized_span(r, 1u << (t - 0xC4u), 0u, v, V_BIN);
    case 0xC7u:
    case 0xC8u:
    case 0xC9u: return r_sized_span(r, 1u << (t - 0xC7u), 1u, v, V_OTHER);
    case 0xD4u:
    case 0xD5u:
    case 0xD6u:
    case 0xD7u:
    case 0xD8u: /* fixext 1..16: type byte + 2^k data bytes */
        return r_span(r, 1u + (1u << (t - 0xD4u)), v, V_OTHER);
    case 0xDCu:
    case 0xDDu: return r_skip_sized(r, 2u << (t - 0xDCu), 1u, depth);
    case 0xDEu:
    case 0xDFu: return r_skip_sized(r, 2u << (t - 0xDEu), 2u, depth);
    default: return false;
    }
}

static bool is_scalar_type(uint8_t t)
{
    return t <= 0xC3u || (t >= 0xCAu && t <= 0xD3u);
}

/* One value; containers (which the frame map never holds) are skipped and read as V_OTHER. */
static bool r_value(mp_reader_t *r, mp_value_t *v, unsigned depth)
{
    if (r->pos >= r->n) {
        return false;
    }
    uint8_t t = r->p[r->pos++];
    v->kind = V_OTHER;
    v->ptr = NULL;
    v->len = 0;
    v->i = 0;
    if (t <= 0x7Fu || t >= 0xE0u) { /* positive and negative fixint */
        v->kind = V_INT;
        v->i = t <= 0x7Fu ? (int64_t)t : (int64_t)t - 256;
        return true;
    }
    if (t <= 0x8Fu) {
        return r_skip_n(r, 2u * (t & 0x0Fu), depth); /* fixmap */
    }
    if (t <= 0x9Fu) {
        return r_skip_n(r, t & 0x0Fu, depth); /* fixarray */
    }
    if (t <= 0xBFu) {
        return r_span(r, t & 0x1Fu, v, V_STR); /* fixstr */
    }
    return is_scalar_type(t) ? r_scalar(r, t, v) : r_sized(r, t, v, depth);
}

static bool key_is(const mp_value_t *k, const char *name)
{
    size_t n = strlen(name);
    return k->kind == V_STR && k->len == n && memcmp(k->ptr, name, n) == 0;
}

/* A flag field: bool, or an integer 0/1 as some writers produce. */
static bool flag_value(const mp_value_t *v, bool *out)
{
    if ((v->kind == V_BOOL || v->kind == V_INT) && (v->i == 0 || v->i == 1)) {
        *out = v->i == 1;
        return true;
    }
    return false;
}

/* The frame map's top: fixmap or map 16 (a frame has 11 keys; map 32 is never written). */
static bool r_map_header(mp_reader_t *r, uint64_t *n_pairs)
{
    uint8_t t = r->p[r->pos++];
    if (t >= 0x80u && t <= 0x8Fu) {
        *n_pairs = t & 0x0Fu;
        return true;
    }
    return t == 0xDEu && r_be(r, 2, n_pairs);
}

/* What the frame is built from, as the map's pairs give it. */
typedef struct {
    bool have_id, have_data, not_classic;
    int64_t id, dlc; /* dlc -1: not given */
    mp_value_t data;
} frame_fields_t;

/* One key/value pair into ff; false when a known key has a bad value. */
static bool take_field(const mp_value_t *key, const mp_value_t *val, frame_fields_t *ff)
{
    bool flag = false;
    if (key_is(key, "arbitration_id")) {
        if (val->kind != V_INT || val->i < 0 || val->i > 0x1FFFFFFF) {
            return false;
        }
        ff->id = val->i;
        ff->have_id = true;
    } else if (key_is(key, "data")) {
        if (val->kind != V_BIN && val->kind != V_NIL) {
            return false;
        }
        ff->data = *val;
        ff->have_data = true;
    } else if (key_is(key, "dlc")) {
        if (val->kind != V_INT || val->i < 0 || val->i > 64) {
            return false;
        }
        ff->dlc = val->i;
    } else if (key_is(key, "is_extended_id") || key_is(key, "is_remote_frame") ||
               key_is(key, "is_error_frame") || key_is(key, "is_fd")) {
        if (!flag_value(val, &flag)) {
            return false;
        }
        ff->not_classic = ff->not_classic || flag;
    } /* timestamp, channel, bitrate_switch, error_state_indicator and unknown keys: ignored */
    return true;
}

/* A classic 11-bit data frame from the fields, or why there is none. */
static ss_mp_result_t frame_from_fields(const frame_fields_t *ff, ss_can_frame_t *frame)
{
    if (ff->not_classic || ff->data.len > 8u) {
        return SS_MP_NOT_CLASSIC;
    }
    if (ff->id > 0x7FF || (ff->dlc >= 0 && (size_t)ff->dlc != ff->data.len)) {
        return SS_MP_MALFORMED; /* python-can's check=True rejects these too */
    }
    frame->id = (uint32_t)ff->id;
    frame->len = (uint8_t)ff->data.len;
    memset(frame->data, 0, sizeof frame->data);
    if (ff->data.len > 0u) {
        memcpy(frame->data, ff->data.ptr, ff->data.len);
    }
    return SS_MP_OK;
}

ss_mp_result_t ss_mp_unpack_frame(const uint8_t *buf, size_t len, ss_can_frame_t *frame)
{
    if (buf == NULL || frame == NULL || len == 0) {
        return SS_MP_MALFORMED;
    }
    mp_reader_t r = {buf, len, 0};
    uint64_t n_pairs;
    if (!r_map_header(&r, &n_pairs)) {
        return SS_MP_MALFORMED;
    }
    frame_fields_t ff = {false, false, false, 0, -1, {V_NIL, 0, NULL, 0}};
    for (uint64_t k = 0; k < n_pairs; k++) {
        mp_value_t key, val;
        if (!r_value(&r, &key, 1) || key.kind != V_STR || !r_value(&r, &val, 1) ||
            !take_field(&key, &val, &ff)) {
            return SS_MP_MALFORMED;
        }
    }
    if (r.pos != r.n || !ff.have_id || !ff.have_data) {
        return SS_MP_MALFORMED; /* trailing bytes or a required key missing */
    }
    return frame_from_fields(&ff, frame);
}
