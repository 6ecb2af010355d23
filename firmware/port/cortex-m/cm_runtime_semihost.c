/*
 * cm_exit / cm_fault for running under QEMU: the program's result becomes the emulator's exit
 * status through semihosting. A board port replaces this file (e.g. with a reset or a safe-state
 * loop that keeps the CAN bus quiet).
 */
#include "cm_runtime.h"
#include "semihost.h"

void cm_exit(int status)
{
    cm_sh_exit(status);
}

/* Formats an unsigned number in decimal into buf (at least 11 bytes); returns buf. */
static char *u32_to_dec(uint32_t v, char *buf)
{
    char tmp[11];
    int n = 0;
    do {
        tmp[n++] = (char)('0' + (v % 10u));
        v /= 10u;
    } while (v != 0u);
    int i = 0;
    while (n > 0) {
        buf[i++] = tmp[--n];
    }
    buf[i] = '\0';
    return buf;
}

void cm_fault(uint32_t ipsr)
{
    char num[11];
    cm_sh_write0("cm: unhandled exception ");
    cm_sh_write0(u32_to_dec(ipsr & 0x1FFu, num));
    cm_sh_write0(" (3 = HardFault)\n");
    cm_sh_exit(CM_EXIT_FAULT);
}
