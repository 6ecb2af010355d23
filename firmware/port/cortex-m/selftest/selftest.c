/*
 * Self-test of the Cortex-M infrastructure, independent of the controller: start-up (.data
 * copied, .bss zeroed, stack painted), the FPU on the M4F, semihosting output, file writes and
 * exit status, and a marked region whose instruction count is known exactly (for the QEMU
 * instruction-counting plugin). tests/cross/test_infrastructure.py runs it under QEMU.
 *
 * Command line (from `-semihosting-config arg=...`): "selftest" runs the checks and exits 0 when
 * all pass; "selftest exit N" exits with status N; "selftest fault" executes an undefined
 * instruction to exercise the fault handler; "selftest spin N" runs the marked loop of
 * 2N+1 instructions between the two markers, N in 1..100000; "selftest lmul" writes the
 * 64-bit products of a fixed pseudo-random and edge-case operand list to lmul.out (the test
 * recomputes them in Python: on the M0 they go through the port's __aeabi_lmul).
 */
#include <stdint.h>

#include "cm_marker.h"
#include "cm_runtime.h"
#include "semihost.h"

/* Checked at start: initialised data must have been copied, zero data zeroed. */
static volatile uint32_t data_word = 0x12345678u;
static volatile uint32_t bss_words[16];

/* selftest/spin.S: a loop of exactly 2n+1 instructions for n >= 1. */
void selftest_spin(uint32_t n);

static int streq(const char *a, const char *b)
{
    while (*a != '\0' && *a == *b) {
        a++;
        b++;
    }
    return *a == *b;
}

/* Parses a decimal number; returns -1 on anything else. */
static int32_t parse_dec(const char *s)
{
    int32_t v = 0;
    if (*s == '\0') {
        return -1;
    }
    for (; *s != '\0'; s++) {
        if (*s < '0' || *s > '9' || v > 10000000) {
            return -1;
        }
        v = v * 10 + (int32_t)(*s - '0');
    }
    return v;
}

static int run_checks(void)
{
    int failures = 0;
    if (data_word != 0x12345678u) {
        cm_sh_write0("selftest: .data not copied\n");
        failures++;
    }
    for (unsigned i = 0; i < 16u; i++) {
        if (bss_words[i] != 0u) {
            cm_sh_write0("selftest: .bss not zeroed\n");
            failures++;
            break;
        }
    }
    /* The stack was painted at reset: well below the current SP it must still be intact. */
    if (__stack_limit[0] != CM_STACK_PAINT_WORD) {
        cm_sh_write0("selftest: stack not painted\n");
        failures++;
    }
    uint32_t hw = cm_stack_high_water();
    if (hw == 0u || hw > 512u) {
        cm_sh_write0("selftest: implausible stack high-water mark\n");
        failures++;
    }
#if defined(CM_HAS_FPU)
    {
        /* Would fault (NOCP UsageFault -> HardFault) if Reset_Handler had not enabled CP10/11. */
        volatile float a = 1.5f;
        volatile float b = 2.25f;
        volatile float c = a * b;
        if (c != 3.375f) {
            cm_sh_write0("selftest: FPU multiply wrong\n");
            failures++;
        }
    }
#endif
    int h = cm_sh_open("selftest.out", CM_SH_OPEN_WB);
    if (h < 0 || cm_sh_write(h, "cpgwalk selftest\n", 17u) != 0 || cm_sh_close(h) != 0) {
        cm_sh_write0("selftest: semihosting file write failed\n");
        failures++;
    }
    cm_sh_write0(failures == 0 ? "selftest: ok\n" : "selftest: FAILED\n");
    return failures == 0 ? 0 : 1;
}

/* xorshift64* (Marsaglia's xorshift with Vigna's multiplier): the test replays the same sequence. */
static uint64_t rng_state = 0x9E3779B97F4A7C15ull;
static uint64_t rng_next(void)
{
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    return rng_state * 0x2545F4914F6CDD1Dull;
}

#define LMUL_EDGES 12u
#define LMUL_RANDOM 2048u

static int run_lmul(void)
{
    static const int64_t edge[LMUL_EDGES] = {0, 1, -1, 2, INT32_MAX, INT32_MIN, (int64_t)UINT32_MAX,
                                             INT64_MAX, INT64_MIN, 0x10000, -0x10000, 0x7FFF8000};
    volatile int64_t a, b; /* volatile: no constant folding, the helper really runs */
    int64_t p;
    uint8_t buf[8];
    int h = cm_sh_open("lmul.out", CM_SH_OPEN_WB);
    if (h < 0) {
        return 1;
    }
    int bad = 0;
    /* every pair of edges, then random full 64-bit pairs, then random int32 x int32 (the core's case) */
    for (unsigned i = 0; i < LMUL_EDGES * LMUL_EDGES + 2u * LMUL_RANDOM; i++) {
        if (i < LMUL_EDGES * LMUL_EDGES) {
            a = edge[i / LMUL_EDGES];
            b = edge[i % LMUL_EDGES];
        } else if (i < LMUL_EDGES * LMUL_EDGES + LMUL_RANDOM) {
            a = (int64_t)rng_next();
            b = (int64_t)rng_next();
        } else {
            a = (int32_t)(uint32_t)rng_next();
            b = (int32_t)(uint32_t)rng_next();
        }
        p = a * b;
        /* the low 64 bits, as the C unsigned product defines them */
        const uint64_t u = (uint64_t)p;
        for (unsigned k = 0; k < 8u; k++) {
            buf[k] = (uint8_t)(u >> (8u * k));
        }
        bad |= cm_sh_write(h, buf, 8u);
    }
    bad |= cm_sh_close(h);
    return bad != 0;
}

int main(void)
{
    char cmd[64];
    if (cm_sh_get_cmdline(cmd, sizeof cmd) != 0) {
        cm_sh_write0("selftest: no command line\n");
        return 2;
    }
    /* split into at most three words */
    char *w[3] = {cmd, "", ""};
    int nw = 1;
    for (char *p = cmd; *p != '\0' && nw < 3; p++) {
        if (*p == ' ') {
            *p = '\0';
            w[nw++] = p + 1;
        }
    }
    if (nw == 1) {
        return run_checks();
    }
    if (streq(w[1], "exit")) {
        int32_t v = parse_dec(w[2]);
        return v < 0 ? 2 : (int)v;
    }
    if (streq(w[1], "fault")) {
        __asm__ volatile(".short 0xde00"); /* UDF #0: permanently undefined */
        return 3;
    }
    if (streq(w[1], "lmul")) {
        return run_lmul();
    }
    if (streq(w[1], "spin")) {
        int32_t n = parse_dec(w[2]);
        if (n < 1 || n > 100000) {
            return 2;
        }
        cm_mark_begin();
        selftest_spin((uint32_t)n);
        cm_mark_end();
        return 0;
    }
    cm_sh_write0("selftest: unknown command\n");
    return 2;
}
