/*
 * cm_exit / cm_fault for a board without a debugger: there is nobody to report to, so the core
 * parks with interrupts off (the CAN peripheral is left without new frames: the servos' own
 * watchdogs - their RPDO timeout - take them to a safe state). A production port would rather
 * let the hardware watchdog reset the part and record the fault first.
 */
#include "cm_runtime.h"

__attribute__((noreturn)) static void park(void)
{
    __asm__ volatile("cpsid i" ::: "memory");
    for (;;) {
        __asm__ volatile("wfi" ::: "memory");
    }
}

void cm_exit(int status)
{
    (void)status;
    park();
}

void cm_fault(uint32_t ipsr)
{
    (void)ipsr;
    park();
}
