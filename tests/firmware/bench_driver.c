/* bench_driver.c - runs the fixed-point controller for the benchmark (tests/bench/bench_firmware.py):
 *   bench_driver N_JOINTS learn|free TICKS
 * learn: TICKS ticks from cpg_learn() on (frequency adaptation with readout learning);
 * free:  learns the teacher until the CPG is free-running, then TICKS free-running ticks.
 * Only the measured ticks go through bench_tick(), so `valgrind --tool=callgrind
 * --toggle-collect=bench_tick` counts exactly them. Prints ticks, ns per tick, final mode. */
#define _POSIX_C_SOURCE 199309L
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "cpg.h"
#include "drv_teacher.h"

#define FREQ_HZ 4.5

static cpg_t cpg;

__attribute__((noinline)) int bench_tick(cpg_t *c, const int32_t *teach, int32_t *out)
{
    return cpg_tick(c, teach, out);
}

static double now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec * 1e9 + ts.tv_nsec;
}

int main(int argc, char **argv)
{
    cpg_config_t cfg;
    int32_t teach[CPG_MAX_JOINTS], out[CPG_MAX_JOINTS];
    unsigned n, j;
    uint32_t k = 0, ticks, i;
    int free_run, mode = 0;
    double dt, t0, t1;
    if (argc != 4 || (strcmp(argv[2], "learn") && strcmp(argv[2], "free"))) {
        fprintf(stderr, "usage: %s N_JOINTS learn|free TICKS\n", argv[0]);
        return 2;
    }
    n = (unsigned)atoi(argv[1]);
    free_run = strcmp(argv[2], "free") == 0;
    ticks = (uint32_t)atol(argv[3]);
    if (cpg_default_config(&cfg, CPG_LAYOUT_TWO_LAYER, n) != CPG_OK || cpg_init(&cpg, &cfg) != CPG_OK) {
        fprintf(stderr, "bench_driver: bad joint count %u\n", n);
        return 2;
    }
    cpg_learn(&cpg);
    dt = cfg.tick_us * 1e-6;
    if (free_run) {
        for (; k < (uint32_t)(300.0 / dt) && cpg.mode != CPG_MODE_FREE; k++) {
            for (j = 0; j < n; j++) teach[j] = drv_q27(drv_walk(k * dt, FREQ_HZ, j));
            cpg_tick(&cpg, teach, out);
        }
        if (cpg.mode != CPG_MODE_FREE) {
            fprintf(stderr, "bench_driver: did not reach free running\n");
            return 1;
        }
        t0 = now_ns();
        for (i = 0; i < ticks; i++) mode = bench_tick(&cpg, NULL, out);
        t1 = now_ns();
    } else {
        /* teacher samples precomputed so libm stays out of the timing */
        int32_t *tq = malloc(sizeof(int32_t) * n * ticks); /* test driver only; the core has no heap */
        if (!tq) return 1;
        for (i = 0; i < ticks; i++)
            for (j = 0; j < n; j++) tq[i * n + j] = drv_q27(drv_walk(i * dt, FREQ_HZ, j));
        t0 = now_ns();
        for (i = 0; i < ticks; i++) mode = bench_tick(&cpg, tq + (size_t)i * n, out);
        t1 = now_ns();
        free(tq);
    }
    printf("ticks %u ns_per_tick %.1f mode %d overflow %u\n", (unsigned)ticks, (t1 - t0) / ticks, mode,
           (unsigned)cpg.fx.overflow);
    return 0;
}
