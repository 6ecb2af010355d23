/*
 * Cortex-M start-up for ARMv6-M (Cortex-M0) and ARMv7E-M (Cortex-M4F), one file for both.
 *
 * Reset_Handler runs before any C code: it enables the FPU on parts that have one (before the
 * first floating-point instruction could execute), copies .data from flash, zeroes .bss, paints
 * the stack with a pattern (so the golden runner can measure the stack's high-water mark),
 * then calls main() and hands its return value to cm_exit().
 * Only ARMv6-M instructions are used in the common path (low registers, flag-setting ALU ops),
 * so the same source assembles for both targets. The symbols come from ld/cortex-m-sections.ld.
 */
    .syntax unified
    .thumb

/* ---- vector table: placed first in flash (address 0) by the linker script ------------- */
    .section .isr_vector, "a", %progbits
    .align 2
    .globl cm_vector_table
    .type cm_vector_table, %object
cm_vector_table:
    .word __stack_top            /*  0 initial main stack pointer */
    .word Reset_Handler          /*  1 */
    .word NMI_Handler            /*  2 */
    .word HardFault_Handler      /*  3 */
    .word MemManage_Handler      /*  4 reserved on ARMv6-M */
    .word BusFault_Handler       /*  5 reserved on ARMv6-M */
    .word UsageFault_Handler     /*  6 reserved on ARMv6-M */
    .word 0, 0, 0, 0             /*  7-10 reserved */
    .word SVC_Handler            /* 11 */
    .word DebugMon_Handler       /* 12 reserved on ARMv6-M */
    .word 0                      /* 13 reserved */
    .word PendSV_Handler         /* 14 */
    .word SysTick_Handler        /* 15 */
    /* device interrupts: a board port names the ones it uses (e.g. the CAN controller's) */
    .rept CM_NUM_IRQ
    .word Default_Handler
    .endr
    .size cm_vector_table, . - cm_vector_table

/* ---- reset ------------------------------------------------------------------------------- */
    .section .text.Reset_Handler, "ax", %progbits
    .align 1
    .globl Reset_Handler
    .type Reset_Handler, %function
    .thumb_func
Reset_Handler:
#if defined(CM_HAS_FPU)
    /* CPACR (0xE000ED88): full access to CP10 and CP11, i.e. the FPU (ARMv7-M ARM, B3.2.20).
     * DSB/ISB so that the next instruction already sees the FPU enabled. */
    ldr   r0, =0xE000ED88
    ldr   r1, [r0]
    ldr   r2, =(0xF << 20)
    orrs  r1, r1, r2
    str   r1, [r0]
    dsb
    isb
#endif
    /* .data: copy word by word from its load address in flash to RAM (both 4-aligned). */
    ldr   r0, =__data_load
    ldr   r1, =__data_start
    ldr   r2, =__data_end
1:  cmp   r1, r2
    bhs   2f
    ldr   r3, [r0]
    str   r3, [r1]
    adds  r0, r0, #4
    adds  r1, r1, #4
    b     1b
2:  /* .bss: zero */
    ldr   r1, =__bss_start
    ldr   r2, =__bss_end
    movs  r3, #0
3:  cmp   r1, r2
    bhs   4f
    str   r3, [r1]
    adds  r1, r1, #4
    b     3b
4:  /* stack: paint everything below the current SP (nothing is on the stack yet) */
    ldr   r1, =__stack_limit
    mov   r2, sp
    ldr   r3, =CM_STACK_PAINT
5:  cmp   r1, r2
    bhs   6f
    str   r3, [r1]
    adds  r1, r1, #4
    b     5b
6:  bl    main
    bl    cm_exit                /* r0 = main's return value; does not return */
7:  b     7b
    .pool
    .size Reset_Handler, . - Reset_Handler

/* ---- default handlers: weak, so the port or the application can override each one -------- */
    .section .text.Default_Handler, "ax", %progbits
    .align 1
    .globl Default_Handler
    .type Default_Handler, %function
    .thumb_func
Default_Handler:
    /* An exception nobody handles: report it (cm_fault prints and exits under QEMU). */
    mrs   r0, ipsr
    bl    cm_fault
8:  b     8b
    .size Default_Handler, . - Default_Handler

    .macro weak_handler name
    .weak \name
    .thumb_set \name, Default_Handler
    .endm
    weak_handler NMI_Handler
    weak_handler HardFault_Handler
    weak_handler MemManage_Handler
    weak_handler BusFault_Handler
    weak_handler UsageFault_Handler
    weak_handler SVC_Handler
    weak_handler DebugMon_Handler
    weak_handler PendSV_Handler
    weak_handler SysTick_Handler
