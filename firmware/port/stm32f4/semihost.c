/* semihost.c: see semihost.h. */
#include "semihost.h"

#include <string.h>

int32_t ss_sh_open(const char *path, uint32_t mode)
{
    uint32_t args[3] = {(uint32_t)path, mode, (uint32_t)strlen(path)};
    return (int32_t)ss_semihost(SS_SH_OPEN, args);
}

void ss_sh_close(int32_t fh)
{
    uint32_t args[1] = {(uint32_t)fh};
    (void)ss_semihost(SS_SH_CLOSE, args);
}

uint32_t ss_sh_read(int32_t fh, void *buf, uint32_t len)
{
    uint32_t args[3] = {(uint32_t)fh, (uint32_t)buf, len};
    uint32_t not_read = ss_semihost(SS_SH_READ, args);
    return not_read <= len ? len - not_read : 0u;
}

uint32_t ss_sh_write(int32_t fh, const void *buf, uint32_t len)
{
    uint32_t args[3] = {(uint32_t)fh, (uint32_t)buf, len};
    uint32_t not_written = ss_semihost(SS_SH_WRITE, args);
    return not_written <= len ? len - not_written : 0u;
}

uint32_t ss_sh_cmdline(char *buf, uint32_t len)
{
    uint32_t args[2] = {(uint32_t)buf, len};
    return ss_semihost(SS_SH_GET_CMDLINE, args) == 0u ? args[1] : 0u;
}

int32_t ss_sh_flen(int32_t fh)
{
    uint32_t args[1] = {(uint32_t)fh};
    return (int32_t)ss_semihost(SS_SH_FLEN, args);
}

int32_t ss_sh_seek(int32_t fh, uint32_t pos)
{
    uint32_t args[2] = {(uint32_t)fh, pos};
    return (int32_t)ss_semihost(SS_SH_SEEK, args);
}

void ss_sh_exit(int ok)
{
    (void)ss_semihost(SS_SH_EXIT, (const void *)(ok ? SS_SH_EXIT_OK : SS_SH_EXIT_ERROR));
    for (;;) {
    }
}
