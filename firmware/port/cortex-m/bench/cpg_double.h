/*
 * BENCHMARK ONLY - not part of the controller. prefix cpgd_.
 *
 * The two-layer CPG tick (firmware/core/cpg_twolayer.c, cpg.c) written in double precision, for
 * one purpose: to count what the same per-tick work costs in floating point on the Cortex-M
 * targets (soft-float on the M0, and on the M4F too, whose FPU is single precision only). Same algorithm, same order
 * of operations, natural floating-point forms: x*y instead of rounded shifted products, a division
 * and sqrt() where the core uses Newton reciprocals (fix_div, fix_unit_ratio), no saturation.
 * It implements what a tick does in the learning stage (CPG_STAGE_ADAPT: teacher statistics, LMS
 * on the readouts, the teacher-period seed of tau1, frequency adaptation in every sub-step) and in
 * free running (readout only, unforced generator); the rare once-per-cycle steps after the lock
 * (snap with its probe oscillator, anneal, trim) are not ported, so the benchmark compares
 * learning ticks in ADAPT with learning ticks in ADAPT, and free ticks with free ticks.
 * Only + - * / and sqrt are used (IEEE-exact on every target), so its results too are the same
 * bit for bit on the host and under QEMU.
 *
 * Why it is a second writing and not the core's source compiled for double: the core's arithmetic
 * is the fix.h calls themselves (each product rounded and shifted in int64, each sum saturated
 * and counted, Newton reciprocals instead of divisions), so there is no expression a type switch
 * could turn into floating point, and the natural double form is what the benchmark is to
 * measure. It is held to the core instead: tests/cross/test_double_port.py checks each stage it
 * ports against the fixed-point run of the same inputs (ADAPT: h within 1e-3; FREE: h frozen,
 * the readout continuous, one period) and its bits on the targets against the host's.
 */
#ifndef CPG_DOUBLE_H
#define CPG_DOUBLE_H

#include <stdint.h>

#include "cpg.h" /* CPG_MAX_JOINTS, CPG_MAX_HARMONICS, the mode and stage numbers */

typedef struct {
    double re, im;
} cpgd_cplx_t;

typedef struct {
    double ue, uf, ve, vf, h;
} cpgd_osc_t;

typedef struct {
    double y_prev, frac, h_sum, period, h_mean;
    uint32_t steps, crossings;
} cpgd_cross_t;

typedef struct {
    unsigned n, nh, S, rhythm;
    double beta, w, u0, k0, mu_n, h0, inv_sub, step_s;
    double lim_lo[CPG_MAX_JOINTS], lim_hi[CPG_MAX_JOINTS];
    uint8_t mode, stage, have_sample, tseeded, tarmed, tcrossings;
    cpgd_osc_t osc;
    cpgd_cross_t cross;
    double k;
    double w_[CPG_MAX_JOINTS][1 + 2 * CPG_MAX_HARMONICS]; /* readout weights */
    double mean[CPG_MAX_JOINTS], mad[CPG_MAX_JOINTS], eabs[CPG_MAX_JOINTS];
    double f_prev, f_cur, f_gain, err, h_mean_prev;
    cpgd_cplx_t z, rot;
    double dphi, phase_period, since;
    uint32_t n_samples, tcross_ticks, ticks, cycles;
    double tcross_frac, tper[2];
} cpgd_t;

/* The core's default configuration (cpg_default_config) for the two-layer layout, in double. */
int cpgd_init(cpgd_t *c, unsigned n_joints, const double *lim_lo, const double *lim_hi);
void cpgd_learn(cpgd_t *c);
void cpgd_free_run(cpgd_t *c);
/* teach: n joint angles (rad) or NULL; out: n targets. Returns the mode. */
int cpgd_tick(cpgd_t *c, const double *teach, double *out);

#endif /* CPG_DOUBLE_H */
