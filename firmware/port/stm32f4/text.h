/* text.h: tiny bounded string builder for the boot and fault report lines (no printf: newlib's
 * costs several KB of flash). Always NUL-terminates; truncates rather than overflows. */
#ifndef SS_PORT_TEXT_H
#define SS_PORT_TEXT_H

#include <stdint.h>

typedef struct {
    char *buf;
    uint32_t cap; /* bytes in buf, including the NUL */
    uint32_t len;
} ss_text_t;

void ss_text_init(ss_text_t *t, char *buf, uint32_t cap);
void ss_text_str(ss_text_t *t, const char *s);
void ss_text_u32(ss_text_t *t, uint32_t v); /* decimal */
void ss_text_hex(ss_text_t *t, uint32_t v); /* 0x%08x */

#endif /* SS_PORT_TEXT_H */
