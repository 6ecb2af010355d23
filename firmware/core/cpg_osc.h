/*
 * cpg_osc.h - the adaptive Matsuoka oscillator (two mutually inhibiting neurons), fixed step,
 * Q4.27 throughout. The equations are the corrected reading of the paper (firmware/core/README.md):
 *
 *   tau1 ue' = u0 - ue - beta ve - w [uf]+ + K F / 2
 *   tau1 uf' = u0 - uf - beta vf - w [ue]+ - K F / 2      (antisymmetric forcing)
 *   tau2 ve' = -ve + [ue]+,  tau2 vf' = -vf + [uf]+,  tau2 = 2 tau1
 *   tau1'    = + K F (ve - vf) / sqrt(y^2 + (ve - vf)^2),  y = [ue]+ - [uf]+
 *
 * The state keeps h = dt / tau1 instead of tau1, so a forward-Euler step needs no division:
 *   x += h * f(x)  (ue, uf),  v += (h/2) * g(x)  (ve, vf),
 *   h' = -(dt / tau1^2) tau1'  =>  h += -h^2 * K F s   with s = (ve - vf)/sqrt(...)
 * and s comes from fix_unit_ratio (power-of-two scaling + Newton inverse sqrt).
 * Free oscillation: omega ~ 0.70431 / tau1 (beta = w = 2.5; the Euler step shifts it by O(h)).
 */
#ifndef CPG_OSC_H
#define CPG_OSC_H

#include <stdint.h>
#include "fix.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Oscillator state (plain data; exported/imported as part of cpg_params_t). */
typedef struct {
    int32_t ue_q27, uf_q27; /* membrane potentials */
    int32_t ve_q27, vf_q27; /* adaptation (fatigue) states */
    int32_t h_q27;          /* dt / tau1, the frequency state (dimensionless) */
} cpg_osc_t;

/* Fixed coefficients of the neuron pair. */
typedef struct {
    int32_t beta_q27; /* self inhibition (adaptation) gain */
    int32_t w_q27;    /* mutual inhibition gain */
    int32_t u0_q27;   /* tonic input */
} cpg_osc_coef_t;

/* Upward zero-crossing detector of y with sub-step interpolation; measures periods in steps and
 * the cycle mean of h. */
typedef struct {
    int32_t y_prev_q27;    /* y after the previous step */
    int32_t frac_q27;      /* crossing position inside the step of the last crossing, (0, 1] */
    uint32_t steps;        /* steps since the step of the last crossing */
    int64_t h_sum;         /* sum of h over the running cycle (Q4.27 units) */
    int32_t period_q16;    /* last full period, in steps (Q15.16); 0 until two crossings */
    int32_t h_mean_q27;    /* mean h over the last full cycle */
    uint32_t crossings;    /* crossings seen */
} cpg_osc_cross_t;

/* State near the limit cycle's start: a small kick on ue so the pair leaves the symmetric point. */
void cpg_osc_init(cpg_osc_t *o, int32_t h_q27);
/* y = [ue]+ - [uf]+ */
int32_t cpg_osc_output(const cpg_osc_t *o);
/* One Euler step. kf_q27 = K * F (the coupling times the teaching signal; 0 when free).
 * adapt != 0 also integrates the frequency state h. Returns y after the step. */
int32_t cpg_osc_step(cpg_osc_t *o, fix_ctx_t *ctx, const cpg_osc_coef_t *k, int32_t kf_q27,
                     int adapt);

void cpg_osc_cross_init(cpg_osc_cross_t *x, int32_t y_q27);
/* Feed the output after a step and the h used in it; returns 1 on an upward crossing (then
 * period_q16, h_mean_q27 and frac_q27 are fresh), else 0. */
int cpg_osc_cross_update(cpg_osc_cross_t *x, fix_ctx_t *ctx, int32_t y_q27, int32_t h_q27);

#ifdef __cplusplus
}
#endif
#endif /* CPG_OSC_H */
