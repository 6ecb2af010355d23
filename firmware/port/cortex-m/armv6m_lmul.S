/*
 * __aeabi_lmul for ARMv6-M (Cortex-M0/M0+/M1): the 64-bit multiply of the ARM run-time ABI
 * ("Run-time ABI for the Arm Architecture", 4.2 "The long long helper functions":
 * r1:r0 = low 64 bits of (r1:r0 * r3:r2)), written for the Q4.27 products of the controller.
 *
 * ARMv6-M has only MULS (32 x 32 -> low 32), so every int64 product the core forms calls this
 * helper; libgcc's generic __muldi3 took about half of the M0's instructions per tick
 * (python -m tests.cross.profile). Here: the cross terms with two MULS, the 32 x 32 -> 64 unsigned
 * product of the low words from four 16 x 16 partial products, about 22 instructions in all.
 * Exact for every input (tests/cross/test_infrastructure.py checks it against Python on QEMU).
 * Linked into the Cortex-M0 images instead of libgcc's (cortex-m.mk: CM_FAST_LMUL).
 */
    .syntax unified
    .thumb
    .section .text.__aeabi_lmul, "ax", %progbits
    .align 1
    .globl __aeabi_lmul
    .type __aeabi_lmul, %function
    .thumb_func
__aeabi_lmul:
    push  {r4, r5}
    /* cross terms: a_hi * b_lo + a_lo * b_hi, only their low 32 bits matter */
    muls  r1, r2, r1            /* r1 = a_hi * b_lo */
    muls  r3, r0, r3            /* r3 = a_lo * b_hi */
    adds  r1, r1, r3            /* r1 = cross */
    /* a_lo * b_lo as 64 bits: x = r0, y = r2, halves xl xh yl yh */
    uxth  r3, r0                /* xl */
    lsrs  r4, r0, #16           /* xh */
    uxth  r5, r2                /* yl */
    lsrs  r2, r2, #16           /* yh */
    movs  r0, r3
    muls  r0, r5, r0            /* p0 = xl * yl */
    muls  r3, r2, r3            /* p1 = xl * yh */
    muls  r5, r4, r5            /* p2 = xh * yl */
    muls  r2, r4, r2            /* p3 = xh * yh (high word so far) */
    adds  r3, r3, r5            /* mid = p1 + p2, carry = 2^32 of mid = 2^48 of the product */
    bcc   1f
    movs  r4, #1
    lsls  r4, r4, #16
    adds  r2, r2, r4
1:  lsls  r4, r3, #16           /* mid << 16: low part */
    lsrs  r5, r3, #16           /* mid >> 16: high part */
    adds  r0, r0, r4            /* low word */
    adcs  r2, r2, r5            /* high word of a_lo * b_lo */
    adds  r1, r1, r2            /* + cross */
    pop   {r4, r5}
    bx    lr
    .size __aeabi_lmul, . - __aeabi_lmul
