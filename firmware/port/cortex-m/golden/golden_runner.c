/*
 * The golden runner (golden_runner.h): the same source on the host and on every Cortex-M target.
 */
#include "golden_runner.h"

#include <stddef.h>
#include <stdint.h>

#include "cpg.h"
#include "golden_expected.h"
#include "golden_io.h"
#include "golden_trace.h"
#include "golden_vectors.h"

/* The controller instance and its I/O: statically allocated by the application, as on the MCU
 * (the configuration alone is ~200 bytes; it has no business on a 2 KiB stack). */
static cpg_t ctl;
static cpg_config_t cfg;
static int32_t teach[CPG_MAX_JOINTS];
static int32_t out[CPG_MAX_JOINTS];

static int put_status(int rc)
{
    cpg_status_t s;
    cpg_get_status(&ctl, &s);
    int bad = 0;
    bad |= golden_trace_u32((uint32_t)rc);
    bad |= golden_trace_u32(s.mode);
    bad |= golden_trace_u32(s.stage);
    bad |= golden_trace_u32(s.teacher_needed);
    bad |= golden_trace_u32((uint32_t)s.omega_q16);
    bad |= golden_trace_u32((uint32_t)s.period_q16);
    bad |= golden_trace_u32((uint32_t)s.h_q27);
    bad |= golden_trace_u32((uint32_t)s.tau1_q27);
    bad |= golden_trace_u32((uint32_t)s.k_q27);
    bad |= golden_trace_u32((uint32_t)s.err_q27);
    bad |= golden_trace_u32(s.ticks);
    bad |= golden_trace_u32(s.cycles);
    bad |= golden_trace_u32(s.overflow);
    bad |= golden_trace_u32(s.missed);
    return bad;
}

int golden_run(void)
{
    const golden_vectors_t *v = &golden_vectors;
    const unsigned n = v->n_joints;
    fix_ctx_t conv; /* saturation count of the bus-unit conversions (must stay 0) */

    if (n < 1u || n > CPG_MAX_JOINTS || v->teach_pos == NULL || v->lim_lo_q27 == NULL || v->lim_hi_q27 == NULL) {
        return golden_fail(GOLDEN_E_VECTORS, "vectors: bad joint count or no data");
    }
    if (cpg_default_config(&cfg, (cpg_layout_t)v->layout, n) != CPG_OK) {
        return golden_fail(GOLDEN_E_CONFIG, "no default configuration");
    }
    for (unsigned j = 0; j < n; j++) {
        cfg.lim_lo_q27[j] = v->lim_lo_q27[j];
        cfg.lim_hi_q27[j] = v->lim_hi_q27[j];
    }
    if (cpg_init(&ctl, &cfg) != CPG_OK) {
        return golden_fail(GOLDEN_E_CONFIG, "controller configuration rejected");
    }
    fix_ctx_init(&conv);
    const int perturb = golden_io_perturb();
    if (perturb) {
        golden_io_log("golden: perturbed run (one teacher sample + 1 LSB)\n");
    }
    golden_trace_start();
    if (golden_io_open() != 0) {
        return golden_fail(GOLDEN_E_IO, "cannot open the trace");
    }
    golden_log_kv("joints", (int32_t)n);
    golden_log_kv("learn_ticks", (int32_t)v->learn_ticks);
    golden_log_kv("free_ticks", (int32_t)v->free_ticks);
    golden_log_kv("calibration_pairs", (int32_t)GOLDEN_CALIBRATION_PAIRS);

    /* The fixed cost of a marker pair (read by the benchmark from the first intervals). */
    for (unsigned i = 0; i < GOLDEN_CALIBRATION_PAIRS; i++) {
        golden_io_mark_begin();
        golden_io_mark_end();
    }

    int bad = golden_trace_u32(GOLDEN_TRACE_MAGIC);
    bad |= golden_trace_u32(GOLDEN_TRACE_VERSION);
    bad |= golden_trace_u32(n);
    bad |= golden_trace_u32(v->learn_ticks);
    bad |= golden_trace_u32(v->free_ticks);

    if (cpg_learn(&ctl) != CPG_OK) {
        return golden_fail(GOLDEN_E_CONFIG, "cpg_learn refused");
    }
    const uint32_t total = v->learn_ticks + v->free_ticks;
    for (uint32_t t = 0; t < total && bad == 0; t++) {
        const int32_t *tp = NULL;
        if (t < v->learn_ticks) {
            const int16_t *raw = &v->teach_pos[(size_t)t * n];
            for (unsigned j = 0; j < n; j++) {
                teach[j] = fix_from_pos_bus(&conv, raw[j]);
            }
            if (perturb && t == GOLDEN_PERTURB_TICK) {
                teach[GOLDEN_PERTURB_JOINT] =
                    fix_from_pos_bus(&conv, (int16_t)(raw[GOLDEN_PERTURB_JOINT] + 1));
            }
            tp = teach;
        } else if (t == v->learn_ticks) {
            /* Teacher off. With auto_free the controller may already be free running. */
            cpg_status_t s;
            cpg_get_status(&ctl, &s);
            if (s.mode == CPG_MODE_LEARNING || s.mode == CPG_MODE_LOCKED) {
                if (cpg_free_run(&ctl) != CPG_OK) {
                    return golden_fail(GOLDEN_E_TICK, "cpg_free_run refused");
                }
            }
        }
        golden_io_mark_begin();
        const int rc = cpg_tick(&ctl, tp, out);
        golden_io_mark_end();
        if (rc < 0) {
            golden_log_kv("tick", (int32_t)t);
            golden_log_kv("rc", (int32_t)rc);
            return golden_fail(GOLDEN_E_TICK, "cpg_tick returned an error");
        }
        for (unsigned j = 0; j < n; j++) {
            bad |= golden_trace_u32((uint32_t)out[j]);
        }
        bad |= put_status(rc);
    }
    if (bad != 0 || golden_trace_flush() != 0 || golden_io_close() != 0) {
        return golden_fail(GOLDEN_E_IO, "trace write failed");
    }

    /* Spot values: the last outputs and status, readable without the trace. */
    cpg_status_t s;
    cpg_get_status(&ctl, &s);
    golden_log_kv("final_mode", (int32_t)s.mode);
    golden_log_kv("final_omega_q16", s.omega_q16);
    golden_log_kv("final_tau1_q27", s.tau1_q27);
    golden_log_kv("final_overflow", (int32_t)s.overflow);
    golden_log_kv("conversion_overflow", (int32_t)conv.overflow);
    for (unsigned j = 0; j < n; j++) {
        char key[24];
        char *p = golden_fmt_str(key, "final_out_q27_");
        (void)golden_fmt_u32(p, j);
        golden_log_kv(key, out[j]);
    }
    golden_log_digest();
    golden_io_report();
    if (golden_expected.valid) {
        const uint64_t d = golden_trace_digest();
        int same = golden_expected.n_joints == n && (uint32_t)(d >> 32) == golden_expected.digest_hi
                   && (uint32_t)d == golden_expected.digest_lo;
        for (unsigned j = 0; j < n && same; j++) {
            same = out[j] == golden_expected.final_out_q27[j];
        }
        if (!same) {
            return golden_fail(GOLDEN_E_MISMATCH, "results differ from the host run's");
        }
        golden_io_log("golden: matches the host run\n");
    }
    golden_io_log("golden: done\n");
    return GOLDEN_OK;
}
