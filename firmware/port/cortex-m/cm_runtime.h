/*
 * What the start-up code expects from the C side, and the stack-painting constants, prefix cm_.
 */
#ifndef CM_RUNTIME_H
#define CM_RUNTIME_H

#include <stdint.h>

/* Word written over the whole stack at reset; must match CM_STACK_PAINT in cortex-m.mk. */
#define CM_STACK_PAINT_WORD 0xC5A5F00Du

/* Exit status used when an unhandled exception (HardFault etc.) ends the program. */
#define CM_EXIT_FAULT 0x7E

/* Linker-script symbols (ld/cortex-m-sections.ld). */
extern uint32_t __stack_limit[];
extern uint32_t __stack_top[];

/* Called by Reset_Handler with main()'s return value; ends the program. */
__attribute__((noreturn)) void cm_exit(int status);

/* Called by Default_Handler with the active exception number (IPSR). */
__attribute__((noreturn)) void cm_fault(uint32_t ipsr);

/* Deepest stack use since reset in bytes, found by scanning the painted stack from below. */
uint32_t cm_stack_high_water(void);

#endif /* CM_RUNTIME_H */
