/* cpg_perjoint.c - CPG_LAYOUT_PER_JOINT (cpg.h, the paper's figure 2): one adaptive oscillator per
 * joint forced by its own teacher; per joint the stages ADAPT -> SNAP -> TRIM -> DONE, and the
 * tick. */
#include "cpg.h"
#include "cpg_internal.h"

#include <stddef.h>

/* ---------------------------------------------------------------- per-joint cycle logic */

/* The per-joint schedule (cpg.h; the measurements behind it: firmware/core/README.md) */
#define PJ_FAR 3u         /* teacher crossings in one cycle meaning "far below the teacher" */
#define PJ_BOOST_SHIFT 2u /* while far, K doubles up to k0 * 2^2 (and at most 4) */
#define PJ_FREE_SKIP 2u   /* free cycles ignored after F = 0: the limit cycle settles to ~1e-6 */
#define PJ_FREE_CYCLES 2u /* free periods measured per trim round (a free oscillator repeats) */
#define PJ_TRIM_ROUNDS 2u /* the second round removes the curvature of N(h) h = const */

/* the cycle mean of tau1 (as h) moved less than `stationary` since the last cycle */
static int stationary(const cpg_t *c, unsigned j)
{
    const int64_t now = c->cross[j].h_mean_q27, prev = c->h_mean_prev_q27[j];
    const int64_t d = now > prev ? now - prev : prev - now;
    return prev > 0 && d * FIX_ONE <= (int64_t)c->cfg.stationary_q27 * now;
}

static void pj_measure_reset(cpg_t *c, unsigned j)
{
    c->pj_per_sum[j] = 0;
    c->pj_h_sum[j] = 0;
    c->pj_n[j] = 0u;
    c->pj_tsum[j] = 0u;
    c->still[j] = 0u;
}

/* K doubled, up to k0 * 2^PJ_BOOST_SHIFT (at most 4): far from the teacher the adaptation's pull
 * is second order in K, and a weakly forced oscillator stays in a p:q resonance for good */
static void pj_boost(cpg_t *c, unsigned j)
{
    const int64_t cap64 = (int64_t)c->cfg.k0_q27 << PJ_BOOST_SHIFT;
    const int32_t cap = cap64 > 4 * (int64_t)FIX_ONE ? 4 * FIX_ONE : (int32_t)cap64;
    c->k_q27[j] = c->k_q27[j] > cap / 2 ? cap : c->k_q27[j] * 2;
}

static void per_joint_cycle(cpg_t *c, unsigned j)
{
    fix_ctx_t *fx = &c->fx;
    const cpg_osc_cross_t *x = &c->cross[j];
    const unsigned m = c->pj_tn[j]; /* the teacher's upward crossings during this cycle */
    c->pj_tn[j] = 0u;
    switch ((cpg_stage_t)c->jstage[j]) {
    case CPG_STAGE_ADAPT:
        if (m >= PJ_FAR) {
            pj_boost(c, j);
            c->still[j] = 0u;
            break;
        }
        /* the paper's K schedule with a trigger that fires: halve K each time the cycle mean of
         * tau1 has been stationary for lock_cycles cycles, down to k_min; then snap */
        c->still[j] = (uint16_t)(stationary(c, j) ? c->still[j] + 1u : 0u);
        if (c->still[j] >= c->cfg.lock_cycles) {
            c->still[j] = 0u;
            if ((c->k_q27[j] >> 1) >= c->cfg.k_min_q27) {
                c->k_q27[j] >>= 1;
            } else {
                c->jstage[j] = (uint8_t)CPG_STAGE_SNAP;
                pj_measure_reset(c, j);
            }
        }
        break;
    case CPG_STAGE_SNAP:
        /* still entrained and adapting: over measure_cycles cycles the mean period is the
         * teacher's and the mean h is where the rule holds it (its bias included) */
        if (!stationary(c, j)) {
            c->jstage[j] = (uint8_t)CPG_STAGE_ADAPT; /* lost the lock: adapt again */
            pj_measure_reset(c, j);
            break;
        }
        c->pj_per_sum[j] += x->period_q16;
        c->pj_h_sum[j] += x->h_mean_q27;
        c->pj_tsum[j] = (uint16_t)(c->pj_tsum[j] + m);
        c->pj_n[j]++;
        if (c->pj_n[j] >= c->cfg.measure_cycles) {
            if (c->pj_tsum[j] + 1u < c->pj_n[j] || c->pj_tsum[j] > c->pj_n[j] + 1u) {
                /* not one teacher period per cycle: a p:q resonance, not the teacher's frequency */
                pj_boost(c, j);
                c->jstage[j] = (uint8_t)CPG_STAGE_ADAPT;
                pj_measure_reset(c, j);
                break;
            }
            c->pj_per_e_q16[j] = fix_div_s64_u32(fx, c->pj_per_sum[j], c->pj_n[j]);
            c->osc[j].h_q27 = fix_div_s64_u32(fx, c->pj_h_sum[j], c->pj_n[j]); /* tau1 frozen */
            c->k_q27[j] = 0; /* F = 0 */
            c->jstage[j] = (uint8_t)CPG_STAGE_TRIM;
            c->pj_round[j] = 0u;
            pj_measure_reset(c, j);
        }
        break;
    case CPG_STAGE_TRIM:
        /* F = 0: the natural period at h against the teacher's; N h is nearly constant in h, so
         * h <- h N_natural / N_teacher removes the rule's bias and the Euler step's shift. After
         * a correction the next period is already the new one (the cycle's shape hardly moves) */
        if (c->pj_round[j] == 0u && c->still[j] < PJ_FREE_SKIP) {
            c->still[j]++;
            break;
        }
        c->pj_per_sum[j] += x->period_q16;
        c->pj_n[j]++;
        if (c->pj_n[j] >= PJ_FREE_CYCLES) {
            /* bounded to +-1/16: the adaptation left tau1 within a few per cent */
            const int32_t ratio = fix_clamp(fix_ratio_u64(fx, (uint64_t)c->pj_per_sum[j],
                                                          (uint64_t)c->pj_per_e_q16[j] * c->pj_n[j]),
                                            FIX_ONE - (FIX_ONE >> 4), FIX_ONE + (FIX_ONE >> 4));
            c->osc[j].h_q27 = fix_mul(fx, c->osc[j].h_q27, ratio);
            c->pj_round[j]++;
            pj_measure_reset(c, j);
            if (c->pj_round[j] >= PJ_TRIM_ROUNDS) {
                c->jstage[j] = (uint8_t)CPG_STAGE_DONE;
            }
        }
        break;
    default:
        break;
    }
    c->h_mean_prev_q27[j] = x->h_mean_q27;
}

static void per_joint_mode_update(cpg_t *c)
{
    unsigned j, adapting_n = 0u, done = 0u;
    for (j = 0u; j < c->cfg.n_joints; j++) {
        adapting_n += c->jstage[j] == (uint8_t)CPG_STAGE_ADAPT;
        done += c->jstage[j] == (uint8_t)CPG_STAGE_DONE;
    }
    c->stage = c->jstage[0];
    /* LOCKED once no oscillator adapts freely; back to LEARNING when a snap found no lock */
    c->mode = (uint8_t)(adapting_n > 0u ? CPG_MODE_LEARNING : CPG_MODE_LOCKED);
    if (done == c->cfg.n_joints && c->teacher_needed) {
        c->teacher_needed = 0u;
        c->have_params = 1u;
        if (c->cfg.auto_free) {
            c->mode = (uint8_t)CPG_MODE_FREE;
        }
    }
}

/* per-joint: tau1 adapts in ADAPT and, still entrained, while the snap measures */
static int adapting(const cpg_t *c, unsigned j)
{
    return c->jstage[j] == (uint8_t)CPG_STAGE_ADAPT || c->jstage[j] == (uint8_t)CPG_STAGE_SNAP;
}

/* per-joint: count the teacher's upward crossings of its mean (armed half a MAD below it) */
static void pj_teacher_cross(cpg_t *c, unsigned j, int32_t q)
{
    const int32_t d = fix_sub(&c->fx, q, c->mean_q27[j]);
    if (d < -(c->mad_q27[j] >> 1)) {
        c->pj_tarm[j] = 1u;
    } else if (c->pj_tarm[j] && d >= 0) {
        c->pj_tarm[j] = 0u;
        if (c->pj_tn[j] != UINT16_MAX) {
            c->pj_tn[j]++;
        }
    }
}

void cpg_tick_per_joint(cpg_t *c, const int32_t *teach, int32_t *out)
{
    fix_ctx_t *fx = &c->fx;
    const unsigned n = c->cfg.n_joints, S = c->cfg.substeps;
    const int learning = c->mode == (uint8_t)CPG_MODE_LEARNING || c->mode == (uint8_t)CPG_MODE_LOCKED;
    const int have = learning && teach != NULL;
    unsigned j, s;
    if (learning && teach == NULL) {
        c->missed++;
    }
    for (j = 0u; j < n; j++) {
        out[j] = fix_clamp(cpg_osc_output(&c->osc[j]), c->cfg.lim_lo_q27[j], c->cfg.lim_hi_q27[j]);
        c->f_prev_q27[j] = c->f_cur_q27[j];
        c->f_cur_q27[j] = have ? fix_clamp(teach[j], -CPG_F_LIMIT_Q27, CPG_F_LIMIT_Q27) : 0;
        if (have) {
            cpg_teacher_stats(c, j, c->f_cur_q27[j]);
            pj_teacher_cross(c, j, c->f_cur_q27[j]);
            if (!c->have_sample) {
                c->f_prev_q27[j] = c->f_cur_q27[j];
            }
        }
    }
    if (have) {
        c->have_sample = 1u;
        if (c->n_samples != UINT32_MAX) {
            c->n_samples++;
        }
    }
    for (j = 0u; j < n; j++) {
        for (s = 1u; s <= S; s++) {
            const int32_t k = c->mode == (uint8_t)CPG_MODE_FREE ? 0 : c->k_q27[j];
            const int32_t kf = k != 0 ? fix_mul(fx, k, cpg_forcing_at(c, j, s)) : 0;
            const int32_t h = c->osc[j].h_q27;
            const int32_t y = cpg_osc_step(&c->osc[j], fx, &c->coef, kf, learning && adapting(c, j));
            if (cpg_osc_cross_update(&c->cross[j], fx, y, h)) {
                if (j == 0u) {
                    c->cycles++;
                }
                if (learning) {
                    per_joint_cycle(c, j);
                }
            }
        }
    }
    if (learning) {
        per_joint_mode_update(c);
    }
}
