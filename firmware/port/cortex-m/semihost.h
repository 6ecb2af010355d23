/*
 * ARM semihosting for Cortex-M (ARMv6-M and ARMv7-M), prefix cm_sh_.
 *
 * Semihosting is how the target talks to the debugger/emulator: the program executes
 * `BKPT 0xAB` with the operation number in r0 and a pointer to an argument block in r1
 * (ARM "Semihosting for AArch32 and AArch64", version 3.0, section "The semihosting
 * interface"). QEMU implements it with `-semihosting-config enable=on,target=native`.
 * On a real board without a debugger attached BKPT escalates to HardFault, so only the
 * QEMU golden runner and the benchmarks link this file; a board port does not.
 */
#ifndef CM_SEMIHOST_H
#define CM_SEMIHOST_H

#include <stddef.h>
#include <stdint.h>

/* Operation numbers from the semihosting specification. */
#define CM_SH_SYS_OPEN          0x01
#define CM_SH_SYS_CLOSE         0x02
#define CM_SH_SYS_WRITE0        0x04
#define CM_SH_SYS_WRITE         0x05
#define CM_SH_SYS_GET_CMDLINE   0x15
#define CM_SH_SYS_EXIT          0x18
#define CM_SH_SYS_EXIT_EXTENDED 0x20

/* Reason code of SYS_EXIT: ADP_Stopped_ApplicationExit. */
#define CM_SH_ADP_APPLICATION_EXIT 0x20026u

/* Mode numbers of SYS_OPEN (the fopen() modes in the specification's table). */
#define CM_SH_OPEN_RB 1 /* "rb" */
#define CM_SH_OPEN_WB 5 /* "wb" */

/* Writes a NUL-terminated string to the debugger console. */
void cm_sh_write0(const char *s);

/* Opens a file on the host; returns a handle >= 0 or -1. */
int cm_sh_open(const char *path, int mode);

/* Writes n bytes to an open handle; returns 0 when everything was written. */
int cm_sh_write(int handle, const void *buf, size_t n);

/* Closes a handle; returns 0 on success. */
int cm_sh_close(int handle);

/* Copies the command line the emulator was given (QEMU: `-semihosting-config arg=...`) into
 * buf as a NUL-terminated string; returns 0 on success, -1 if there is none or it is too long. */
int cm_sh_get_cmdline(char *buf, size_t size);

/* Ends the emulation with `status` as the emulator's exit status (SYS_EXIT_EXTENDED). */
__attribute__((noreturn)) void cm_sh_exit(int status);

#endif /* CM_SEMIHOST_H */
