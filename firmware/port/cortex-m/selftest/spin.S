/* selftest_spin(n): a loop of exactly 2n+1 instructions for n >= 1 (SUBS+BNE per pass, then
 * BX LR), the known quantity the instruction-counting plugin is checked against. */
    .syntax unified
    .thumb
    .section .text.selftest_spin, "ax", %progbits
    .align 1
    .globl selftest_spin
    .type selftest_spin, %function
    .thumb_func
selftest_spin:
1:  subs  r0, r0, #1
    bne   1b
    bx    lr
    .size selftest_spin, . - selftest_spin
