/*
 * BENCHMARK ONLY: the golden runner's loop around the double-precision CPG (cpg_double.h), on the
 * same recorded inputs, with the same markers around each tick. It defines golden_run(), so it
 * links with the same golden_io_* and golden_trace_* as the fixed-point runner.
 * Trace (little-endian): "CPGD", version 1, n_joints, learn_ticks, free_ticks, then per tick the
 * n outputs and the generator's h as IEEE doubles (low word first), and the mode.
 */
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "cpg_double.h"
#include "golden_io.h"
#include "golden_runner.h"
#include "golden_trace.h"
#include "golden_vectors.h"

static cpgd_t ctl;
static double teach[CPG_MAX_JOINTS];
static double out[CPG_MAX_JOINTS];
static double lim_lo[CPG_MAX_JOINTS];
static double lim_hi[CPG_MAX_JOINTS];

#define Q27_TO_RAD (1.0 / 134217728.0)

static int put_double(double x)
{
    uint64_t u;
    memcpy(&u, &x, sizeof u);
    return golden_trace_u32((uint32_t)u) | golden_trace_u32((uint32_t)(u >> 32));
}

int golden_run(void)
{
    const golden_vectors_t *v = &golden_vectors;
    const unsigned n = v->n_joints;
    if (n < 1u || n > CPG_MAX_JOINTS) {
        return golden_fail(GOLDEN_E_VECTORS, "vectors: bad joint count");
    }
    for (unsigned j = 0; j < n; j++) {
        lim_lo[j] = (double)v->lim_lo_q27[j] * Q27_TO_RAD;
        lim_hi[j] = (double)v->lim_hi_q27[j] * Q27_TO_RAD;
    }
    if (cpgd_init(&ctl, n, lim_lo, lim_hi) != 0) {
        return golden_fail(GOLDEN_E_CONFIG, "double CPG rejected the configuration");
    }
    golden_trace_start();
    if (golden_io_open() != 0) {
        return golden_fail(GOLDEN_E_IO, "cannot open the trace");
    }
    golden_io_log("golden: benchmark-only double-precision CPG\n");
    golden_log_kv("joints", (int32_t)n);
    golden_log_kv("learn_ticks", (int32_t)v->learn_ticks);
    golden_log_kv("free_ticks", (int32_t)v->free_ticks);
    golden_log_kv("calibration_pairs", (int32_t)GOLDEN_CALIBRATION_PAIRS);
    for (unsigned i = 0; i < GOLDEN_CALIBRATION_PAIRS; i++) {
        golden_io_mark_begin();
        golden_io_mark_end();
    }
    int bad = golden_trace_u32(0x44475043u); /* "CPGD" */
    bad |= golden_trace_u32(1u);
    bad |= golden_trace_u32(n);
    bad |= golden_trace_u32(v->learn_ticks);
    bad |= golden_trace_u32(v->free_ticks);
    cpgd_learn(&ctl);
    const uint32_t total = v->learn_ticks + v->free_ticks;
    for (uint32_t t = 0; t < total && bad == 0; t++) {
        const double *tp = NULL;
        if (t < v->learn_ticks) {
            const int16_t *raw = &v->teach_pos[(size_t)t * n];
            for (unsigned j = 0; j < n; j++) {
                teach[j] = (double)raw[j] * 1e-4; /* bus unit: 1e-4 rad/LSB */
            }
            tp = teach;
        } else if (t == v->learn_ticks) {
            cpgd_free_run(&ctl);
        }
        golden_io_mark_begin();
        const int mode = cpgd_tick(&ctl, tp, out);
        golden_io_mark_end();
        for (unsigned j = 0; j < n; j++) {
            bad |= put_double(out[j]);
        }
        bad |= put_double(ctl.osc.h);
        bad |= golden_trace_u32((uint32_t)mode);
    }
    if (bad != 0 || golden_trace_flush() != 0 || golden_io_close() != 0) {
        return golden_fail(GOLDEN_E_IO, "trace write failed");
    }
    golden_log_digest();
    golden_io_report();
    golden_io_log("golden: done\n");
    return GOLDEN_OK;
}
