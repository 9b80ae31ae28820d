/* text.c: see text.h. */
#include "text.h"

static void put(ss_text_t *t, char c)
{
    if (t->cap != 0u && t->len + 1u < t->cap) {
        t->buf[t->len++] = c;
        t->buf[t->len] = '\0';
    }
}

void ss_text_init(ss_text_t *t, char *buf, uint32_t cap)
{
    t->buf = buf;
    t->cap = cap;
    t->len = 0u;
    if (cap != 0u) {
        buf[0] = '\0';
    }
}

void ss_text_str(ss_text_t *t, const char *s)
{
    while (*s != '\0') {
        put(t, *s++);
    }
}

void ss_text_u32(ss_text_t *t, uint32_t v)
{
    char digits[10];
    uint32_t n = 0u;
    do {
        digits[n++] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v != 0u);
    while (n != 0u) {
        put(t, digits[--n]);
    }
}

void ss_text_hex(ss_text_t *t, uint32_t v)
{
    static const char hex[] = "0123456789abcdef";
    ss_text_str(t, "0x");
    for (int shift = 28; shift >= 0; shift -= 4) {
        put(t, hex[(v >> (uint32_t)shift) & 0xFu]);
    }
}
