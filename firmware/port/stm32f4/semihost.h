/* semihost.h: ARM semihosting calls (BKPT 0xAB), the subset the images use. Under QEMU with
 * -semihosting-config enable=on,target=native they reach the host; on a board without a debugger
 * the HardFault handler steps over them (fault.h). */
#ifndef SS_PORT_SEMIHOST_H
#define SS_PORT_SEMIHOST_H

#include <stdint.h>

enum {
    SS_SH_OPEN = 0x01,
    SS_SH_CLOSE = 0x02,
    SS_SH_WRITE0 = 0x04,
    SS_SH_WRITE = 0x05,
    SS_SH_READ = 0x06,
    SS_SH_SEEK = 0x0A,
    SS_SH_FLEN = 0x0C,
    SS_SH_GET_CMDLINE = 0x15,
    SS_SH_EXIT = 0x18
};

#define SS_SH_MODE_RB    1u       /* fopen "rb" */
#define SS_SH_MODE_WB    5u       /* fopen "wb" */
#define SS_SH_EXIT_OK    0x20026u /* ADP_Stopped_ApplicationExit: QEMU exits 0 */
#define SS_SH_EXIT_ERROR 0x20023u /* ADP_Stopped_RunTimeErrorUnknown: QEMU exits 1 */

static inline uint32_t ss_semihost(uint32_t op, const void *arg)
{
    register uint32_t r0 __asm("r0") = op;
    register const void *r1 __asm("r1") = arg;
    __asm volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

static inline void ss_sh_write0(const char *s)
{
    (void)ss_semihost(SS_SH_WRITE0, s);
}

int32_t ss_sh_open(const char *path, uint32_t mode); /* handle, or -1 */
void ss_sh_close(int32_t fh);
uint32_t ss_sh_read(int32_t fh, void *buf, uint32_t len);        /* bytes read (0 at end) */
uint32_t ss_sh_write(int32_t fh, const void *buf, uint32_t len); /* bytes written */
uint32_t ss_sh_cmdline(char *buf, uint32_t len);                 /* length, 0 on failure */
int32_t ss_sh_flen(int32_t fh);                                  /* file length, or -1 */
int32_t ss_sh_seek(int32_t fh, uint32_t pos);                    /* 0, or negative */
__attribute__((noreturn)) void ss_sh_exit(int ok);

#endif /* SS_PORT_SEMIHOST_H */
