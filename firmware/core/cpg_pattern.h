/*
 * cpg_pattern.h - the per-joint adaptive Fourier readout (the CPG's pattern layer) and the phase
 * rotor it reads from.
 *
 * Phase: a unit complex number z = exp(i phi), phi uniform in time, slaved to the rhythm
 * generator: at every upward zero crossing of the generator (interpolated inside the sub-step)
 * phi is re-synchronised to 2 pi * (steps since the crossing) / (generator period), and between
 * crossings z is rotated once per tick by exp(i 2 pi S / period). In free running the generator
 * period is constant, so the re-synchronisation is seamless. (The Matsuoka state's own angle is
 * far from uniform - 1.3 rad peak-to-peak - and a readout on it fits a walking pattern to only
 * ~5 % RMS; a uniform phase fits it exactly.)
 *
 * Readout: out = w0 + sum_k (a_k Re z^k + b_k Im z^k), k = 1..nh, powers by complex
 * multiplication (no trig). Weights learn by normalised LMS: w += mu e basis / (1 + nh).
 */
#ifndef CPG_PATTERN_H
#define CPG_PATTERN_H

#include <stdint.h>
#include "fix.h"

#ifdef __cplusplus
extern "C" {
#endif

#define CPG_PATTERN_MAX_H 6
#define CPG_PATTERN_NW (1 + 2 * CPG_PATTERN_MAX_H)

typedef struct {
    int32_t re_q27, im_q27;
} cpg_cplx_t;

/* Weights of one joint: w[0] offset, w[2k-1] cos coefficient, w[2k] sin coefficient of harmonic
 * k (rad, Q4.27). */
typedef struct {
    int32_t w_q27[CPG_PATTERN_NW];
} cpg_pattern_t;

typedef struct {
    cpg_cplx_t z;          /* exp(i phi) at the current tick */
    cpg_cplx_t rot_tick;   /* exp(i dphi_step * substeps) */
    int32_t dphi_step_q27; /* phase advance per sub-step, rad */
    int32_t period_q16;    /* period (steps) the rotor was built from; 0 = not yet */
} cpg_phase_t;

/* exp(i a) for |a| <= 8 rad: argument halving to <= 0.5, Taylor, then repeated squaring. */
cpg_cplx_t cpg_cplx_expi(fix_ctx_t *ctx, int32_t a_q27);
cpg_cplx_t cpg_cplx_mul(fix_ctx_t *ctx, cpg_cplx_t a, cpg_cplx_t b);
/* z * (3 - |z|^2) / 2: one Newton step back onto the unit circle. */
cpg_cplx_t cpg_cplx_renorm(fix_ctx_t *ctx, cpg_cplx_t z);

void cpg_phase_init(cpg_phase_t *p);
/* Rebuild the per-tick rotor from a measured period (steps, Q15.16, > 1). */
void cpg_phase_set_period(cpg_phase_t *p, fix_ctx_t *ctx, int32_t period_q16, unsigned substeps);
/* Place the phase at `since_q16` steps after the generator's crossing. */
void cpg_phase_sync(cpg_phase_t *p, fix_ctx_t *ctx, int32_t since_q16);
/* Advance by one tick (substeps sub-steps). */
void cpg_phase_advance(cpg_phase_t *p, fix_ctx_t *ctx);

void cpg_pattern_init(cpg_pattern_t *p, int32_t offset_q27);
/* z^1..z^nh into zk[0..nh-1]. */
void cpg_pattern_basis(fix_ctx_t *ctx, cpg_cplx_t z, unsigned nh, cpg_cplx_t *zk);
int32_t cpg_pattern_eval(fix_ctx_t *ctx, const cpg_pattern_t *p, unsigned nh, const cpg_cplx_t *zk);
/* d(out)/d(phi) (rad per rad of phase). */
int32_t cpg_pattern_slope(fix_ctx_t *ctx, const cpg_pattern_t *p, unsigned nh, const cpg_cplx_t *zk);
/* One LMS update with step g = mu * e / (1 + nh) already formed by the caller. */
void cpg_pattern_learn(fix_ctx_t *ctx, cpg_pattern_t *p, unsigned nh, const cpg_cplx_t *zk,
                       int32_t g_q27);

#ifdef __cplusplus
}
#endif
#endif /* CPG_PATTERN_H */
