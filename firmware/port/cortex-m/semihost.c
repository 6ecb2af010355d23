/* ARM semihosting calls for Cortex-M; see semihost.h. */
#include "semihost.h"

/* One semihosting call: BKPT 0xAB, operation in r0, argument block in r1, result in r0.
 * The "memory" clobber makes the compiler write the argument block before the call. */
static int32_t sh_call(int32_t op, const void *arg)
{
    register int32_t r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

static size_t sh_strlen(const char *s)
{
    size_t n = 0;
    while (s[n] != '\0') {
        n++;
    }
    return n;
}

void cm_sh_write0(const char *s)
{
    (void)sh_call(CM_SH_SYS_WRITE0, s);
}

int cm_sh_open(const char *path, int mode)
{
    /* SYS_OPEN block: path, mode, length of the path without the NUL. */
    uint32_t block[3];
    block[0] = (uint32_t)(uintptr_t)path;
    block[1] = (uint32_t)mode;
    block[2] = (uint32_t)sh_strlen(path);
    return (int)sh_call(CM_SH_SYS_OPEN, block);
}

int cm_sh_write(int handle, const void *buf, size_t n)
{
    /* SYS_WRITE returns the number of bytes NOT written. */
    uint32_t block[3];
    block[0] = (uint32_t)handle;
    block[1] = (uint32_t)(uintptr_t)buf;
    block[2] = (uint32_t)n;
    return sh_call(CM_SH_SYS_WRITE, block) == 0 ? 0 : -1;
}

int cm_sh_close(int handle)
{
    uint32_t block[1];
    block[0] = (uint32_t)handle;
    return (int)sh_call(CM_SH_SYS_CLOSE, block);
}

int cm_sh_get_cmdline(char *buf, size_t size)
{
    /* SYS_GET_CMDLINE block: buffer, size in; the emulator overwrites the size with the length. */
    uint32_t block[2];
    block[0] = (uint32_t)(uintptr_t)buf;
    block[1] = (uint32_t)size;
    if (size == 0u || sh_call(CM_SH_SYS_GET_CMDLINE, block) != 0) {
        return -1;
    }
    return 0;
}

void cm_sh_exit(int status)
{
    /* SYS_EXIT_EXTENDED carries an exit code on 32-bit targets, where plain SYS_EXIT
     * can only say "application exit" (0) or anything else (1). */
    uint32_t block[2];
    block[0] = CM_SH_ADP_APPLICATION_EXIT;
    block[1] = (uint32_t)status;
    (void)sh_call(CM_SH_SYS_EXIT_EXTENDED, block);
    for (;;) {
        /* Not reached under QEMU; on a debugger that ignores the call, stop here. */
    }
}
