/* cpg.c - the CPG network: configuration checks, state machine, tick loop (see cpg.h). */
#include "cpg.h"

#include <stddef.h>
#include <string.h>

#define Q27(num, den) ((int32_t)(((int64_t)(num) << FIX_FRAC) / (den))) /* constant ratio */
#define HALF_PI_Q27 210828714
#define EMA_SHIFT 8u          /* teacher statistics: EMA over 256 ticks */
#define BLEND_TICKS_SHIFT 6u  /* teacher -> readout output blend over 64 ticks */
#define PROBE_SKIP 3u         /* probe crossings ignored while it settles on its limit cycle */
#define PROBE_CYCLES 2u       /* probe periods measured (an unforced oscillator repeats to ~1e-6) */
#define F_LIMIT_Q27 ((int32_t)4 << FIX_FRAC)
#define SETTLE_ABSORB 4       /* final settle: LMS time constants at full rate ... */
#define LMS_FINE_SHIFT 2u     /* ... then the rate / 4 ... */
#define SETTLE_END 36         /* ... until 4 + 8 * 4 time constants in all */

/* ---------------------------------------------------------------- configuration */

int cpg_default_config(cpg_config_t *cfg, cpg_layout_t layout, unsigned n_joints)
{
    unsigned j;
    if (cfg == NULL) {
        return CPG_E_NULL;
    }
    if (n_joints < 1u || n_joints > (unsigned)CPG_MAX_JOINTS) {
        return CPG_E_JOINTS;
    }
    if (layout != CPG_LAYOUT_TWO_LAYER && layout != CPG_LAYOUT_PER_JOINT) {
        return CPG_E_LAYOUT;
    }
    memset(cfg, 0, sizeof *cfg);
    cfg->layout = (uint8_t)layout;
    cfg->n_joints = (uint8_t)n_joints;
    cfg->n_harmonics = 4u;
    cfg->rhythm_joint = 0u;
    cfg->auto_free = 1u;
    cfg->anneal_halvings = 6u;
    cfg->seed_from_teacher = 1u;
    cfg->lock_cycles = 5u;
    cfg->measure_cycles = 10u;
    cfg->substeps = 20u;
    cfg->tick_us = 20000u;
    cfg->tau1_q27 = Q27(3, 10);
    cfg->beta_q27 = Q27(5, 2);
    cfg->w_q27 = Q27(5, 2);
    cfg->u0_q27 = Q27(5, 1);
    cfg->k0_q27 = Q27(3, 10); /* two-layer: seeded from the teacher's period, a strong K only hurts */
    cfg->k_min_q27 = Q27(3, 160);
    cfg->stationary_q27 = Q27(2, 1000);
    cfg->mu_q27 = Q27(1, 5);
    cfg->lock_err_q27 = Q27(5, 100);
    if (layout == CPG_LAYOUT_PER_JOINT) {
        cfg->k0_q27 = Q27(9, 10); /* the paper's K0 */
        /* no halving before the snap: the snap and trim remove the rule's bias at any K, and
         * every halving waits lock_cycles more cycles (10 s at 2 rad/s) */
        cfg->k_min_q27 = cfg->k0_q27;
        cfg->lock_cycles = 3u;
        cfg->measure_cycles = 4u;
    }
    for (j = 0u; j < (unsigned)CPG_MAX_JOINTS; j++) {
        cfg->lim_lo_q27[j] = -HALF_PI_Q27;
        cfg->lim_hi_q27[j] = HALF_PI_Q27;
    }
    return CPG_OK;
}

static int in_range(int32_t v, int32_t lo, int32_t hi) { return v >= lo && v <= hi; }

static int check_config(const cpg_config_t *cfg)
{
    unsigned j;
    uint32_t step_us;
    if (cfg->layout != CPG_LAYOUT_TWO_LAYER && cfg->layout != CPG_LAYOUT_PER_JOINT) {
        return CPG_E_LAYOUT;
    }
    if (cfg->n_joints < 1u || cfg->n_joints > (unsigned)CPG_MAX_JOINTS) {
        return CPG_E_JOINTS;
    }
    if (cfg->layout == CPG_LAYOUT_TWO_LAYER && cfg->rhythm_joint >= cfg->n_joints) {
        return CPG_E_JOINTS;
    }
    if (cfg->n_harmonics > CPG_MAX_HARMONICS
        || (cfg->layout == CPG_LAYOUT_TWO_LAYER && cfg->n_harmonics < 1u)) {
        return CPG_E_HARMONICS;
    }
    if (cfg->substeps < 1u || cfg->substeps > 1000u || cfg->tick_us < 1000u || cfg->tick_us > 100000u
        || cfg->tick_us % cfg->substeps != 0u) {
        return CPG_E_TIMING;
    }
    step_us = cfg->tick_us / cfg->substeps;
    if (step_us < 100u || step_us > 10000u) {
        return CPG_E_TIMING;
    }
    if (!in_range(cfg->tau1_q27, Q27(5, 1000), Q27(4, 1))) {
        return CPG_E_PARAM;
    }
    /* Euler stability: h = dt / tau1 <= 0.5, i.e. step_us * 2^28 <= tau1_q27 * 1e6 */
    if (((int64_t)step_us << 28) > (int64_t)cfg->tau1_q27 * 1000000) {
        return CPG_E_TIMING;
    }
    if (!in_range(cfg->beta_q27, 1, 8 * FIX_ONE) || !in_range(cfg->w_q27, 1, 8 * FIX_ONE)
        || !in_range(cfg->u0_q27, 1, 8 * FIX_ONE) || !in_range(cfg->k0_q27, 1, 4 * FIX_ONE)
        || !in_range(cfg->k_min_q27, 1, cfg->k0_q27) || !in_range(cfg->stationary_q27, 1, FIX_ONE / 2)
        || !in_range(cfg->mu_q27, 1, FIX_ONE) || !in_range(cfg->lock_err_q27, 1, FIX_ONE)) {
        return CPG_E_PARAM;
    }
    if (cfg->anneal_halvings > 16u || cfg->lock_cycles < 1u || cfg->lock_cycles > 1000u
        || cfg->measure_cycles < 2u || cfg->measure_cycles > 1000u) {
        return CPG_E_PARAM;
    }
    for (j = 0u; j < cfg->n_joints; j++) {
        if (cfg->lim_lo_q27[j] > cfg->lim_hi_q27[j]) {
            return CPG_E_LIMITS;
        }
    }
    return CPG_OK;
}

/* ---------------------------------------------------------------- state helpers */

static void reset_learning(cpg_t *c)
{
    unsigned j;
    const unsigned n = c->cfg.n_joints;
    for (j = 0u; j < (unsigned)CPG_MAX_JOINTS; j++) {
        cpg_osc_init(&c->osc[j], c->h0_q27);
        cpg_osc_cross_init(&c->cross[j], cpg_osc_output(&c->osc[j]));
        c->k_q27[j] = c->cfg.k0_q27;
        c->h_mean_prev_q27[j] = 0;
        c->still[j] = 0u;
        c->jstage[j] = (uint8_t)CPG_STAGE_ADAPT;
        c->f_prev_q27[j] = 0;
        c->f_cur_q27[j] = 0;
        c->pj_per_sum[j] = 0;
        c->pj_h_sum[j] = 0;
        c->pj_per_e_q16[j] = 0;
        c->pj_n[j] = 0u;
        c->pj_tn[j] = 0u;
        c->pj_tsum[j] = 0u;
        c->pj_tarm[j] = 0u;
        c->pj_round[j] = 0u;
        cpg_pattern_init(&c->pattern[j], 0);
        c->mean_q27[j] = 0;
        c->mad_q27[j] = 0;
        c->eabs_q27[j] = 0;
    }
    (void)n;
    cpg_phase_init(&c->phase);
    c->probe = c->osc[0];
    cpg_osc_cross_init(&c->probe_cross, 0);
    c->f_gain_q27 = FIX_ONE;
    c->n_samples = 0u;
    c->tper_q16[0] = 0;
    c->tper_q16[1] = 0;
    c->tcross_frac_q27 = 0;
    c->tcross_ticks = 0u;
    c->tarmed = 0u;
    c->tseeded = 0u;
    c->tcrossings = 0u;
    c->err_q27 = FIX_ONE;
    c->ok_cycles = 0u;
    c->win_cycles = 0u;
    c->win_stat = 0u;
    c->win_err0_q27 = FIX_ONE;
    c->err_flat = 0u;
    c->h_avg_q27 = 0;
    c->h_avg_prev_q27 = 0;
    c->stage_cycles = 0u;
    c->snap_round = 0u;
    c->halvings_done = 0u;
    c->trim_round = 0u;
    c->trimmed = 0u;
    c->trim_half = 0u;
    c->trim_cycle = 0u;
    c->trim_span = 0u;
    c->trim_ticks = 0u;
    c->settle_ticks = 0u;
    c->trim_num = 0;
    c->trim_den = 0;
    c->trim_lag_a_q27 = 0;
    c->meas_gen = 0;
    c->meas_probe = 0;
    c->meas_gen_n = 0u;
    c->meas_probe_n = 0u;
    c->since_cross_q16 = 0;
    c->blend_q27 = 0;
    c->have_sample = 0u;
}

int cpg_init(cpg_t *c, const cpg_config_t *cfg)
{
    int rc;
    unsigned j;
    if (c == NULL || cfg == NULL) {
        return CPG_E_NULL;
    }
    rc = check_config(cfg);
    if (rc != CPG_OK) {
        return rc;
    }
    memset(c, 0, sizeof *c);
    c->cfg = *cfg;
    fix_ctx_init(&c->fx);
    c->coef.beta_q27 = cfg->beta_q27;
    c->coef.w_q27 = cfg->w_q27;
    c->coef.u0_q27 = cfg->u0_q27;
    c->step_us = cfg->tick_us / cfg->substeps;
    /* sub-step in seconds, Q27, exactly rounded (integer arithmetic at init only) */
    c->step_s_q27 = (int32_t)((((int64_t)c->step_us << FIX_FRAC) + 500000) / 1000000);
    c->h0_q27 = fix_div(&c->fx, c->step_s_q27, cfg->tau1_q27);
    c->mu_n_q27 = fix_div(&c->fx, cfg->mu_q27, (int32_t)(1u + cfg->n_harmonics) << FIX_FRAC);
    c->inv_sub_q27 = fix_div_s64_u32(&c->fx, (int64_t)FIX_ONE, cfg->substeps);
    reset_learning(c);
    for (j = 0u; j < cfg->n_joints; j++) {
        c->out_q27[j] = fix_clamp(0, cfg->lim_lo_q27[j], cfg->lim_hi_q27[j]);
    }
    c->mode = (uint8_t)CPG_MODE_IDLE;
    c->stage = (uint8_t)CPG_STAGE_NONE;
    c->teacher_needed = 1u;
    return CPG_OK;
}

/* ---------------------------------------------------------------- commands */

int cpg_learn(cpg_t *c)
{
    if (c == NULL) {
        return CPG_E_NULL;
    }
    reset_learning(c);
    c->have_params = 0u;
    c->mode = (uint8_t)CPG_MODE_LEARNING;
    c->stage = (uint8_t)CPG_STAGE_ADAPT;
    c->teacher_needed = 1u;
    return CPG_OK;
}

int cpg_free_run(cpg_t *c)
{
    if (c == NULL) {
        return CPG_E_NULL;
    }
    if (c->mode == (uint8_t)CPG_MODE_IDLE && !c->have_params) {
        return CPG_E_STATE;
    }
    c->mode = (uint8_t)CPG_MODE_FREE;
    c->blend_q27 = FIX_ONE;
    return CPG_OK;
}

int cpg_stop(cpg_t *c)
{
    if (c == NULL) {
        return CPG_E_NULL;
    }
    if (c->mode != (uint8_t)CPG_MODE_IDLE) {
        c->have_params = 1u; /* whatever was learned can be played again */
    }
    c->mode = (uint8_t)CPG_MODE_IDLE;
    return CPG_OK;
}

/* ---------------------------------------------------------------- two-layer cycle logic */

static int stationary(const cpg_t *c, unsigned j)
{
    const int64_t now = c->cross[j].h_mean_q27, prev = c->h_mean_prev_q27[j];
    const int64_t d = now > prev ? now - prev : prev - now;
    return prev > 0 && d * FIX_ONE <= (int64_t)c->cfg.stationary_q27 * now;
}

static void update_error(cpg_t *c)
{
    unsigned j;
    int64_t se = 0, sa = 0;
    for (j = 0u; j < c->cfg.n_joints; j++) {
        se += c->eabs_q27[j];
        sa += c->mad_q27[j];
    }
    c->err_q27 = sa > 0 ? fix_ratio_u64(&c->fx, (uint64_t)se, (uint64_t)sa) : FIX_ONE;
}

static void start_probe(cpg_t *c)
{
    c->probe = c->osc[0];
    cpg_osc_cross_init(&c->probe_cross, cpg_osc_output(&c->probe));
    c->meas_probe = 0;
    c->meas_probe_n = 0u;
}

/* signed a / b for 64-bit sums (b > 0), both shifted down to fit, in Q4.27 */
static int32_t sratio64(fix_ctx_t *fx, int64_t a, int64_t b)
{
    while (a >= ((int64_t)1 << 30) || a <= -((int64_t)1 << 30) || b >= ((int64_t)1 << 30)) {
        a = fix_rshift_round64(a, 1);
        b = fix_rshift_round64(b, 1);
    }
    if (b <= 0) {
        return 0;
    }
    return fix_div(fx, (int32_t)a, (int32_t)b);
}

static void start_trim(cpg_t *c)
{
    c->trim_half = 0u;
    c->trim_cycle = 0u;
    c->trim_ticks = 0u;
    c->trim_num = 0;
    c->trim_den = 0;
}

#define INV_TWO_PI_Q27 21361415 /* 1 / (2 pi) */
#define TRIM_MIN_TICKS 256u
/* One round: the snap leaves <= 1.3e-4, so over a half (>= 256 ticks, >= measure_cycles / 2
 * cycles) the phase runs < 0.01 rad, inside the lag estimate's linear range (a short coarse
 * round came first while the snap left 7.5e-4) */
#define TRIM_ROUNDS 1u
static void trim_cycle(cpg_t *c)
{
    fix_ctx_t *fx = &c->fx;
    c->trim_cycle++;
    if (c->trim_half == 0u) {
        if (c->trim_cycle >= (c->cfg.measure_cycles + 1u) / 2u && c->trim_ticks >= TRIM_MIN_TICKS) {
            c->trim_lag_a_q27 = sratio64(fx, c->trim_num, c->trim_den);
            c->trim_span = c->trim_cycle;
            c->trim_half = 1u;
            c->trim_cycle = 0u;
            c->trim_ticks = 0u;
            c->trim_num = 0;
            c->trim_den = 0;
        }
    } else if (c->trim_cycle >= c->trim_span) {
        /* the halves' centres are trim_span cycles apart; the lag grows when the generator is
         * slow, so h grows by drift / 2 pi */
        const int32_t lag_b = sratio64(fx, c->trim_num, c->trim_den);
        const int32_t drift = fix_div_s64_u32(fx, (int64_t)lag_b - c->trim_lag_a_q27, c->trim_span);
        /* bounded to +-1/64: a correction larger than the snap can leave means bad data */
        const int32_t rel = fix_clamp(fix_mul(fx, drift, INV_TWO_PI_Q27), -(FIX_ONE >> 6), FIX_ONE >> 6);
        c->osc[0].h_q27 = fix_mac(fx, c->osc[0].h_q27, c->osc[0].h_q27, rel);
        c->trim_round++;
        if (c->trim_round >= TRIM_ROUNDS) {
            c->trimmed = 1u;
            c->stage = (uint8_t)CPG_STAGE_RELEASED;
            c->stage_cycles = 0u;
            c->settle_ticks = 0u;
        } else {
            start_trim(c);
        }
    }
}

/* called on every upward crossing of the generator */
static void two_layer_cycle(cpg_t *c)
{
    fix_ctx_t *fx = &c->fx;
    const cpg_osc_cross_t *x = &c->cross[0];
    update_error(c);
    switch ((cpg_stage_t)c->stage) {
    case CPG_STAGE_ADAPT:
        {
            int stat;
            c->h_avg_prev_q27 = c->h_avg_q27;
            c->h_avg_q27 = c->h_avg_q27 == 0 ? x->h_mean_q27
                                             : fix_add(fx, c->h_avg_q27, fix_shr(fix_sub(fx, x->h_mean_q27, c->h_avg_q27), 2u));
            {
                const int64_t d = (int64_t)c->h_avg_q27 - c->h_avg_prev_q27;
                stat = x->period_q16 > 0 && c->h_avg_prev_q27 > 0
                       && (d < 0 ? -d : d) * FIX_ONE <= (int64_t)c->cfg.stationary_q27 * c->h_avg_q27;
            }
            const int err_low = (int64_t)c->err_q27 < (int64_t)6 * c->cfg.lock_err_q27;
            if (stat && (c->err_q27 < c->cfg.lock_err_q27 || (c->err_flat && err_low))) {
                /* the lock window's periods: entrained and adapting, their mean is the
                 * teacher's period (the snap's target) */
                c->ok_cycles++;
                c->meas_gen += x->period_q16;
                c->meas_gen_n++;
            } else {
                c->ok_cycles = 0u;
                c->meas_gen = 0;
                c->meas_gen_n = 0u;
            }
            c->win_cycles++;
            c->win_stat = (uint16_t)(c->win_stat + (stat ? 1u : 0u));
            if (c->win_cycles >= 2u * c->cfg.lock_cycles) {
                const int64_t de = (int64_t)c->err_q27 - c->win_err0_q27;
                c->err_flat = (de < 0 ? -de : de) <= (int64_t)(c->win_err0_q27 >> 3);
                if (c->err_flat && err_low && 2u * c->win_stat < c->win_cycles
                    && (c->k_q27[0] >> 1) >= c->cfg.k_min_q27) {
                    c->k_q27[0] >>= 1; /* entrained but noisy: quieter adaptation */
                }
                c->win_cycles = 0u;
                c->win_stat = 0u;
                c->win_err0_q27 = c->err_q27;
            }
        }
        if (c->ok_cycles >= c->cfg.lock_cycles) {
            /* lock: freeze tau1 at its cycle mean, measure periods (snap) */
            c->mode = (uint8_t)CPG_MODE_LOCKED;
            c->stage = (uint8_t)CPG_STAGE_SNAP;
            c->osc[0].h_q27 = c->h_avg_q27;
            c->snap_round = 0u;
            start_probe(c);
        }
        break;
    case CPG_STAGE_SNAP:
        if (c->meas_probe_n >= PROBE_CYCLES) {
            /* natural period N_p at h, entrained N_g (the lock window's): N h is nearly
             * constant in h, so h <- h N_p / N_g puts the natural period on the entrained one
             * (second round removes the remaining curvature) */
            /* bounded to +-1/16: the adaptation left tau1 within a few per cent */
            const int32_t ratio = fix_clamp(fix_ratio_u64(&c->fx, (uint64_t)c->meas_probe * c->meas_gen_n,
                                                          (uint64_t)c->meas_gen * c->meas_probe_n),
                                            FIX_ONE - (FIX_ONE >> 4), FIX_ONE + (FIX_ONE >> 4));
            c->osc[0].h_q27 = fix_mul(&c->fx, c->osc[0].h_q27, ratio);
            c->snap_round++;
            if (c->snap_round >= 2u) {
                c->stage = (uint8_t)CPG_STAGE_ANNEAL;
                c->halvings_done = 0u;
            } else {
                start_probe(c);
            }
        }
        break;
    case CPG_STAGE_ANNEAL:
        if (c->halvings_done < c->cfg.anneal_halvings) {
            c->k_q27[0] >>= 1;
            c->halvings_done++;
        } else {
            c->k_q27[0] = 0;
            c->stage = (uint8_t)CPG_STAGE_RELEASED;
            c->stage_cycles = 0u;
        }
        break;
    case CPG_STAGE_TRIM:
        trim_cycle(c);
        break;
    case CPG_STAGE_RELEASED:
        c->stage_cycles++;
        if (c->stage_cycles >= c->cfg.lock_cycles && !c->trimmed) {
            c->stage = (uint8_t)CPG_STAGE_TRIM;
            c->trim_round = 0u;
            start_trim(c);
        } else if (c->stage_cycles >= c->cfg.lock_cycles && c->blend_q27 >= FIX_ONE
                   && (int64_t)c->settle_ticks * c->mu_n_q27 >= (int64_t)SETTLE_END * FIX_ONE) {
            c->stage = (uint8_t)CPG_STAGE_DONE;
            c->teacher_needed = 0u;
            c->have_params = 1u;
            if (c->cfg.auto_free) {
                c->mode = (uint8_t)CPG_MODE_FREE;
            }
        }
        break;
    default:
        break;
    }
    c->h_mean_prev_q27[0] = x->h_mean_q27;
}

/* ---------------------------------------------------------------- per-joint cycle logic */

/* The per-joint schedule (cpg.h; the measurements behind it: firmware/core/README.md) */
#define PJ_FAR 3u         /* teacher crossings in one cycle meaning "far below the teacher" */
#define PJ_BOOST_SHIFT 2u /* while far, K doubles up to k0 * 2^2 (and at most 4) */
#define PJ_FREE_SKIP 2u   /* free cycles ignored after F = 0: the limit cycle settles to ~1e-6 */
#define PJ_FREE_CYCLES 2u /* free periods measured per trim round (a free oscillator repeats) */
#define PJ_TRIM_ROUNDS 2u /* the second round removes the curvature of N(h) h = const */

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

/* ---------------------------------------------------------------- tick */

/* forcing of sub-step s (1..S): the previous sample plus s/S of the step to the current one */
static int32_t forcing_at(const cpg_t *c, unsigned j, unsigned s)
{
    const int64_t diff = (int64_t)c->f_cur_q27[j] - c->f_prev_q27[j];
    const int64_t frac = (int64_t)s * c->inv_sub_q27; /* s/S <= 1 */
    return (int32_t)((int64_t)c->f_prev_q27[j] + fix_rshift_round64(diff * frac, FIX_FRAC));
}

/* EMA shift for the n-th sample: a running mean (rate ~1/n, rounded to a power of two) while
 * warming up, then a fixed EMA over 2^EMA_SHIFT ticks */
static unsigned ema_shift(uint32_t n)
{
    unsigned sh = 0u;
    while (sh < EMA_SHIFT && ((uint32_t)2 << sh) <= n) {
        sh++;
    }
    return sh;
}

static void teacher_stats(cpg_t *c, unsigned j, int32_t q)
{
    fix_ctx_t *fx = &c->fx;
    const unsigned sh = ema_shift(c->n_samples);
    if (!c->have_sample) {
        c->mean_q27[j] = q;
        c->mad_q27[j] = 0;
        if (c->cfg.layout == (uint8_t)CPG_LAYOUT_TWO_LAYER) {
            c->pattern[j].w_q27[0] = q; /* start the readout at the first sample: no step */
        }
        return;
    }
    c->mean_q27[j] = fix_add(fx, c->mean_q27[j], fix_shr(fix_sub(fx, q, c->mean_q27[j]), sh));
    c->mad_q27[j] = fix_add(fx, c->mad_q27[j],
                            fix_shr(fix_sub(fx, fix_abs(fx, fix_sub(fx, q, c->mean_q27[j])), c->mad_q27[j]), sh));
}

/* Teacher period from the upward zero crossings of the normalised rhythm signal (armed below
 * -1/2, so harmonics do not add crossings), interpolated inside the tick. When two consecutive
 * periods agree within 1/16, seed the generator: h = (2 pi / 0.70431) / N (N = period in
 * sub-steps; 2 pi / 0.70431 = 8.92112 is the closed form's steps-per-period times h). */
#define SEED_CONST_Q27 1197391000 /* 8.92112 * 2^27 */
static void teacher_period(cpg_t *c, int have)
{
    fix_ctx_t *fx = &c->fx;
    const int32_t f0 = c->f_prev_q27[0], f1 = c->f_cur_q27[0];
    c->tcross_ticks++;
    if (!have) {
        return; /* only real samples make crossings; lost ones still count as time */
    }
    if (f1 < -(FIX_ONE >> 1)) {
        c->tarmed = 1u;
    }
    if (c->tarmed && f0 < 0 && f1 >= 0) {
        const int32_t fr = fix_div(fx, -f0, fix_sub(fx, f1, f0)); /* (0, 1] */
        if (c->tcrossings > 0u) {
            const int64_t per = ((int64_t)c->tcross_ticks << 16)
                                + fix_rshift_round64((int64_t)fr - c->tcross_frac_q27, FIX_FRAC - 16);
            c->tper_q16[0] = c->tper_q16[1];
            c->tper_q16[1] = fix_sat(fx, per);
            if (c->tper_q16[0] > 0) {
                const int32_t d = c->tper_q16[1] - c->tper_q16[0];
                if ((d < 0 ? -d : d) <= (c->tper_q16[1] >> 4)) {
                    /* period in sub-steps, Q16 */
                    const int64_t nsteps = (int64_t)c->tper_q16[1] * c->cfg.substeps;
                    if (nsteps < ((int64_t)1 << 31)) {
                        const int32_t h = fix_div_s64_u32(fx, (int64_t)SEED_CONST_Q27 << 16, (uint32_t)nsteps);
                        c->osc[0].h_q27 = fix_clamp(h, (int32_t)1 << 10, FIX_ONE >> 1);
                    }
                    c->tseeded = 1u;
                }
            }
        }
        if (c->tcrossings < 255u) {
            c->tcrossings++;
        }
        c->tcross_frac_q27 = fr;
        c->tcross_ticks = 0u;
        c->tarmed = 0u;
    }
}

static void tick_two_layer(cpg_t *c, const int32_t *teach, int32_t *out)
{
    fix_ctx_t *fx = &c->fx;
    const unsigned n = c->cfg.n_joints, nh = c->cfg.n_harmonics, S = c->cfg.substeps;
    const int learning = c->mode == (uint8_t)CPG_MODE_LEARNING || c->mode == (uint8_t)CPG_MODE_LOCKED;
    const int have = learning && teach != NULL;
    const unsigned r = c->cfg.rhythm_joint;
    cpg_cplx_t zk[CPG_MAX_HARMONICS];
    unsigned j, s, cross_s = 0u;
    int32_t cross_f = 0, y_rhythm = 0;
    int32_t qv[CPG_MAX_JOINTS] = {0}; /* all set below; the initialiser quiets -Wmaybe-uninitialized */
    const int fine = c->trimmed && c->stage == (uint8_t)CPG_STAGE_RELEASED
                     && (int64_t)c->settle_ticks * c->mu_n_q27 >= (int64_t)SETTLE_ABSORB * FIX_ONE;
    const int32_t mu = fine ? (c->mu_n_q27 >> LMS_FINE_SHIFT) : c->mu_n_q27;
    int crossed = 0;

    if (learning && teach == NULL) {
        c->missed++;
    }
    /* 0. teacher samples clamped to the joint limits: the CPG learns what the joint can do, and
     * a wild sample cannot throw the readout far */
    for (j = 0u; j < n; j++) {
        qv[j] = have ? fix_clamp(teach[j], c->cfg.lim_lo_q27[j], c->cfg.lim_hi_q27[j]) : 0;
    }
    /* 1. readout at this tick's instant; LMS on the exact teacher sample (at a quarter of the
     * rate in the second part of the final settle) */
    cpg_pattern_basis(fx, c->phase.z, nh, zk);
    for (j = 0u; j < n; j++) {
        int32_t y;
        if (have) {
            teacher_stats(c, j, qv[j]);
        }
        y = cpg_pattern_eval(fx, &c->pattern[j], nh, zk);
        if (j == r) {
            y_rhythm = y;
        }
        if (have) {
            const int32_t e = fix_sub(fx, qv[j], y);
            c->eabs_q27[j] = fix_add(fx, c->eabs_q27[j], fix_shr(fix_sub(fx, fix_abs(fx, e), c->eabs_q27[j]), EMA_SHIFT));
            if (c->stage == (uint8_t)CPG_STAGE_TRIM) {
                const int32_t sl = cpg_pattern_slope(fx, &c->pattern[j], nh, zk);
                c->trim_num += fix_rshift_round64((int64_t)e * sl, FIX_FRAC);
                c->trim_den += fix_rshift_round64((int64_t)sl * sl, FIX_FRAC);
            } else if (c->have_sample) {
                cpg_pattern_learn(fx, &c->pattern[j], nh, zk, fix_mul(fx, mu, e));
            }
        }
        /* 2. output for the same instant */
        if (c->mode == (uint8_t)CPG_MODE_LEARNING) {
            out[j] = have ? qv[j] : y;
        } else if (have) {
            out[j] = fix_mac(fx, qv[j], c->blend_q27, fix_sub(fx, y, qv[j]));
        } else {
            out[j] = y;
        }
        out[j] = fix_clamp(out[j], c->cfg.lim_lo_q27[j], c->cfg.lim_hi_q27[j]);
    }
    if (c->stage == (uint8_t)CPG_STAGE_TRIM) {
        c->trim_ticks++;
    } else if (c->stage == (uint8_t)CPG_STAGE_RELEASED && c->settle_ticks != UINT32_MAX) {
        c->settle_ticks++;
    }
    /* output: the teacher until the readouts have been trimmed and have re-learnt for 4 LMS
     * time constants, then a blend to the readouts (they match the teacher by then); FREE
     * plays the readouts */
    if (fine && c->blend_q27 < FIX_ONE) {
        c->blend_q27 = fix_clamp(c->blend_q27 + (FIX_ONE >> BLEND_TICKS_SHIFT), 0, FIX_ONE);
    }
    /* 3. forcing samples: rhythm joint, offset removed, amplitude normalised (MAD of a sine is
     * 2A/pi, so F = (q - mean) / (MAD pi/2) has amplitude ~1). A lost sample is replaced by the
     * rhythm joint's readout once that is good (error < 4 lock_err), else extrapolated
     * linearly from the last two samples: a hole in the forcing would kick the generator. */
    {
        const int32_t f_older = c->f_prev_q27[0];
        c->f_prev_q27[0] = c->f_cur_q27[0];
        if (have) {
            /* amplitude floor 1/16 rad: gain <= 16, and no forcing from a flat teacher */
            const int32_t amp = fix_mul(fx, c->mad_q27[r], HALF_PI_Q27);
            c->f_gain_q27 = amp > (FIX_ONE >> 4) ? fix_div(fx, FIX_ONE, amp) : 0;
            c->f_cur_q27[0] = fix_clamp(fix_mul(fx, fix_sub(fx, qv[r], c->mean_q27[r]), c->f_gain_q27),
                                        -F_LIMIT_Q27, F_LIMIT_Q27);
            if (!c->have_sample) {
                c->f_prev_q27[0] = c->f_cur_q27[0];
            }
            c->have_sample = 1u;
            if (c->n_samples != UINT32_MAX) {
                c->n_samples++;
            }
        } else if (learning && c->have_sample) {
            int32_t f;
            if ((int64_t)c->err_q27 < (int64_t)4 * c->cfg.lock_err_q27) {
                f = fix_mul(fx, fix_sub(fx, y_rhythm, c->mean_q27[r]), c->f_gain_q27);
            } else {
                f = fix_sub(fx, fix_add(fx, c->f_prev_q27[0], c->f_prev_q27[0]), f_older);
            }
            c->f_cur_q27[0] = fix_clamp(f, -F_LIMIT_Q27, F_LIMIT_Q27);
        } else {
            c->f_cur_q27[0] = 0;
        }
        if (learning && c->cfg.seed_from_teacher && !c->tseeded) {
            teacher_period(c, have);
        }
    }
    /* 4. oscillator sub-steps over [t_k, t_k + tick] */
    for (s = 1u; s <= S; s++) {
        const int32_t k = c->mode == (uint8_t)CPG_MODE_FREE ? 0 : c->k_q27[0];
        const int32_t kf = k != 0 ? fix_mul(fx, k, forcing_at(c, 0u, s)) : 0;
        const int32_t h = c->osc[0].h_q27;
        const int32_t y = cpg_osc_step(&c->osc[0], fx, &c->coef, kf,
                                       c->stage == (uint8_t)CPG_STAGE_ADAPT && c->mode == (uint8_t)CPG_MODE_LEARNING);
        if (cpg_osc_cross_update(&c->cross[0], fx, y, h)) {
            crossed = 1;
            cross_s = s;
            cross_f = c->cross[0].frac_q27;
            c->cycles++;
            if (c->cross[0].period_q16 > 0) {
                cpg_phase_set_period(&c->phase, fx, c->cross[0].period_q16, S);
            }
            if (c->mode != (uint8_t)CPG_MODE_FREE) {
                two_layer_cycle(c);
            }
        }
        if (c->stage == (uint8_t)CPG_STAGE_SNAP && c->mode == (uint8_t)CPG_MODE_LOCKED) {
            const int32_t hp = c->probe.h_q27;
            const int32_t yp = cpg_osc_step(&c->probe, fx, &c->coef, 0, 0);
            if (cpg_osc_cross_update(&c->probe_cross, fx, yp, hp) && c->probe_cross.crossings > PROBE_SKIP
                && c->meas_probe_n < PROBE_CYCLES) {
                c->meas_probe += c->probe_cross.period_q16;
                c->meas_probe_n++;
            }
        }
    }
    /* 5. readout phase at t_k + tick: re-synchronised to the crossing, or rotated one tick */
    if (crossed && c->phase.period_q16 > 0) {
        c->since_cross_q16 = (int32_t)(((int64_t)(S - cross_s) << 16)
                                       + fix_rshift_round64((int64_t)FIX_ONE - cross_f, FIX_FRAC - 16));
        cpg_phase_sync(&c->phase, fx, c->since_cross_q16);
    } else {
        /* saturating: a stalled generator must not overflow it */
        c->since_cross_q16 = fix_add(fx, c->since_cross_q16, (int32_t)S << 16);
        cpg_phase_advance(&c->phase, fx);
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

static void tick_per_joint(cpg_t *c, const int32_t *teach, int32_t *out)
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
        c->f_cur_q27[j] = have ? fix_clamp(teach[j], -F_LIMIT_Q27, F_LIMIT_Q27) : 0;
        if (have) {
            teacher_stats(c, j, c->f_cur_q27[j]);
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
            const int32_t kf = k != 0 ? fix_mul(fx, k, forcing_at(c, j, s)) : 0;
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

int cpg_tick(cpg_t *c, const int32_t *teach_q27, int32_t *out_q27)
{
    unsigned j;
    if (c == NULL || out_q27 == NULL) {
        return CPG_E_NULL;
    }
    c->ticks++;
    if (c->mode == (uint8_t)CPG_MODE_IDLE) {
        for (j = 0u; j < c->cfg.n_joints; j++) {
            out_q27[j] = c->out_q27[j];
        }
        return (int)c->mode;
    }
    if (c->cfg.layout == (uint8_t)CPG_LAYOUT_TWO_LAYER) {
        tick_two_layer(c, teach_q27, out_q27);
    } else {
        tick_per_joint(c, teach_q27, out_q27);
    }
    for (j = 0u; j < c->cfg.n_joints; j++) {
        c->out_q27[j] = out_q27[j];
    }
    return (int)c->mode;
}

/* ---------------------------------------------------------------- status */

static void fill_status(const cpg_t *c, unsigned j, cpg_status_t *s)
{
    fix_ctx_t scratch = c->fx; /* status figures never count as controller overflows */
    const cpg_osc_cross_t *x = &c->cross[j];
    s->mode = c->mode;
    s->stage = c->cfg.layout == (uint8_t)CPG_LAYOUT_TWO_LAYER ? c->stage : c->jstage[j];
    s->teacher_needed = c->teacher_needed;
    s->period_q16 = x->period_q16;
    s->h_q27 = c->osc[j].h_q27;
    s->tau1_q27 = fix_div(&scratch, c->step_s_q27, c->osc[j].h_q27);
    s->k_q27 = c->k_q27[j];
    s->err_q27 = c->err_q27;
    s->omega_q16 = 0;
    if (x->period_q16 > 0) {
        /* omega = 2 pi / (period * dt): (2 pi / dt) in Q16 * 2^16 / period_q16 */
        const int64_t two_pi_over_dt_q32 = ((int64_t)26986075410 * 1000000) / (int64_t)c->step_us;
        s->omega_q16 = fix_div_s64_u32(&scratch, two_pi_over_dt_q32, (uint32_t)x->period_q16);
    }
    s->ticks = c->ticks;
    s->cycles = c->cycles;
    s->overflow = c->fx.overflow;
    s->missed = c->missed;
}

void cpg_get_status(const cpg_t *c, cpg_status_t *s)
{
    if (c == NULL || s == NULL) {
        return;
    }
    fill_status(c, 0u, s);
}

int cpg_get_joint_status(const cpg_t *c, unsigned j, cpg_status_t *s)
{
    if (c == NULL || s == NULL) {
        return CPG_E_NULL;
    }
    if (j >= c->cfg.n_joints) {
        return CPG_E_JOINTS;
    }
    fill_status(c, c->cfg.layout == (uint8_t)CPG_LAYOUT_TWO_LAYER ? 0u : j, s);
    return CPG_OK;
}

/* ---------------------------------------------------------------- export / import */

static uint32_t fletcher32(const cpg_params_t *p)
{
    const uint8_t *b = (const uint8_t *)p;
    const size_t n = offsetof(cpg_params_t, check);
    uint32_t s1 = 0xFFFFu, s2 = 0xFFFFu;
    size_t i;
    for (i = 0u; i < n; i++) {
        s1 = (s1 + b[i]) % 65535u;
        s2 = (s2 + s1) % 65535u;
    }
    return (s2 << 16) | s1;
}

int cpg_export(const cpg_t *c, cpg_params_t *p)
{
    unsigned j;
    if (c == NULL || p == NULL) {
        return CPG_E_NULL;
    }
    memset(p, 0, sizeof *p);
    p->magic = CPG_PARAMS_MAGIC;
    p->version = (uint16_t)CPG_PARAMS_VERSION;
    p->layout = c->cfg.layout;
    p->n_joints = c->cfg.n_joints;
    p->n_harmonics = c->cfg.n_harmonics;
    p->step_us = c->step_us;
    p->period_q16 = c->cross[0].period_q16;
    p->since_q16 = c->since_cross_q16;
    p->cross_steps = c->cross[0].steps;
    p->cross_frac_q27 = c->cross[0].frac_q27;
    p->phase = c->phase.z;
    for (j = 0u; j < c->cfg.n_joints; j++) {
        p->osc[j] = c->osc[j];
        p->pattern[j] = c->pattern[j];
    }
    p->check = fletcher32(p);
    return CPG_OK;
}

/* Import checks. The blob comes from outside (a file, a flash page, the bus): every field is held
 * against the invariants the core relies on, so that an accepted blob can neither reach undefined
 * behaviour (int64 overflow) nor saturate the tick's Q4.27 arithmetic. The bounds, from the
 * arithmetic of the tick:
 *
 * - Phase (two-layer): |z|^2 in [1 - 1/64, 1 + 1/64]. cpg_pattern_basis forms z^k, k <= 6, by
 *   complex products without renormalising, so |z^k| <= (1 + 1/64)^3 = 1.047 < PHASE_ZMAX = 17/16
 *   (the products' rounding adds a few LSB); every tick's renormalisation then pulls |z| back to 1
 *   quadratically. (At |z| = 2.5, z^4 saturates and the next product a.re*b.re - a.im*b.im
 *   overflows int64 in cpg_cplx_mul.)
 * - Readout weights (two-layer): out = (w0 2^27 + sum_k a_k Re z^k + b_k Im z^k) >> 27 is summed
 *   in int64; with |Re z^k|, |Im z^k| <= PHASE_ZMAX, |out| <= |w0| + PHASE_ZMAX sum_i |w_i|. We
 *   require this to be <= PATTERN_MAX = 8 rad: then |acc| <= 2^57 (no int64 overflow) and |out|
 *   < 16 (no saturation), for every phase the rotor can produce. Besides, its swing must stay within
 *   the joint's limits widened by the joint's span + 1/4 rad on each side: a learned readout
 *   reproduces a teacher clamped to the limits, with a small Fourier overshoot; the widening also
 *   covers the triangle inequality's overestimate of the swing.
 * - Oscillator states (free running, F = 0, h <= 1/2): ve, vf move to [ue]+, [uf]+ by the convex
 *   step v += (h/2)([u]+ - v), and ue, uf to u0 - beta v - w [u']+ <= u0 by u += h (...), so
 *   v >= 0 and u, v <= max(u0, start) are invariants of the running oscillator (its start after
 *   cpg_osc_init is ue = 1/8). A state outside STATE_BOX = max(u0, 1/8): u in [-B, B], v in [0, B]
 *   cannot have come from it. And the sub-step's sums must start in range: the right-hand sides
 *   u0 - ue - beta ve - w [uf]+ (and the same for f) within +-RHS_MAX = 8, so the first Euler step
 *   moves u by <= 4 (|u| <= 8 + 4 < 16) and leaves 8 for a forcing K F / 2 <= 4 * 4 / 2. (The
 *   lower edge -B is not an invariant for every gain: u can fall towards u0 (1 - beta - w); for
 *   the configured gains the fuzz target tests/fuzz/cpg_import checks that no accepted blob
 *   saturates anything in two seconds of free running.)
 * - h = dt / tau1: tau1 in the configuration's range 0.005..4 s, and h <= 1/2 (Euler stability,
 *   as cpg_init requires of the initial tau1 and cpg_osc keeps the adapted h).
 * - Period (oscillator 0, sub-steps, Q16): measured (> 0), at least two ticks (an output sampled
 *   once a tick cannot carry a faster rhythm), short enough that the time since the last crossing
 *   (up to 1.25 periods + a tick) fits since_cross_q16 (Q15.16: < 2^15 sub-steps; beyond, it
 *   saturates every tick), and the one of its own h: N h within a factor 2 of the closed form
 *   2 pi / 0.70431 = 8.92 (the Euler step shifts it by O(h), a few per cent).
 * - Crossing detector: the position inside its step in [0, 1]; steps since the crossing at most
 *   1.25 periods + one tick; two-layer: since_q16 is exactly steps + (1 - position) (that is how
 *   the tick keeps it) - an imported controller measures its next period from these.
 * - K is not stored: an imported controller runs with K = 0 (free running).
 * - Entries the layout does not use, and the reserved bytes, are zero (cpg_export writes them so).
 */
#define PHASE_TOL_Q27 (FIX_ONE >> 6)
#define PHASE_ZMAX_NUM 17
#define PHASE_ZMAX_SHIFT 4u
#define PATTERN_MAX_Q27 ((int64_t)8 << FIX_FRAC)
#define RANGE_SLACK_Q27 ((int64_t)FIX_ONE >> 2)
#define RHS_MAX_Q27 ((int64_t)8 << FIX_FRAC)
#define OSC_KICK_Q27 ((int32_t)1 << 24) /* cpg_osc_init's ue */

static int all_zero(const void *p, size_t n)
{
    const uint8_t *b = (const uint8_t *)p;
    size_t i;
    for (i = 0u; i < n; i++) {
        if (b[i] != 0u) {
            return 0;
        }
    }
    return 1;
}

static int64_t abs64(int64_t v) { return v < 0 ? -v : v; } /* |v| < 2^62 here */

static int check_osc(const cpg_t *c, const cpg_osc_t *o)
{
    const int64_t h = o->h_q27, step = c->step_s_q27;
    const int32_t B = c->cfg.u0_q27 > OSC_KICK_Q27 ? c->cfg.u0_q27 : OSC_KICK_Q27;
    int64_t rhs_e, rhs_f;
    /* tau1 = step / h in [0.005, 4] s, h <= 1/2 */
    if (h <= 0 || h > FIX_ONE / 2 || 4 * h < step || 5 * h > 1000 * step) {
        return CPG_E_BLOB_TAU;
    }
    if (o->ue_q27 < -B || o->ue_q27 > B || o->uf_q27 < -B || o->uf_q27 > B || o->ve_q27 < 0
        || o->ve_q27 > B || o->vf_q27 < 0 || o->vf_q27 > B) {
        return CPG_E_BLOB_STATE;
    }
    rhs_e = (int64_t)c->cfg.u0_q27 - o->ue_q27 - (((int64_t)c->cfg.beta_q27 * o->ve_q27) >> FIX_FRAC)
            - (((int64_t)c->cfg.w_q27 * (o->uf_q27 > 0 ? o->uf_q27 : 0)) >> FIX_FRAC);
    rhs_f = (int64_t)c->cfg.u0_q27 - o->uf_q27 - (((int64_t)c->cfg.beta_q27 * o->vf_q27) >> FIX_FRAC)
            - (((int64_t)c->cfg.w_q27 * (o->ue_q27 > 0 ? o->ue_q27 : 0)) >> FIX_FRAC);
    if (abs64(rhs_e) > RHS_MAX_Q27 || abs64(rhs_f) > RHS_MAX_Q27) {
        return CPG_E_BLOB_STATE;
    }
    return CPG_OK;
}

static int check_pattern(const cpg_t *c, unsigned j, const cpg_pattern_t *w)
{
    const unsigned nw = 1u + 2u * c->cfg.n_harmonics;
    const int64_t lo = c->cfg.lim_lo_q27[j], hi = c->cfg.lim_hi_q27[j];
    const int64_t slack = (hi - lo) + RANGE_SLACK_Q27;
    int64_t sum = 0, swing;
    unsigned i;
    for (i = 1u; i < nw; i++) {
        sum += abs64(w->w_q27[i]);
    }
    swing = (sum * PHASE_ZMAX_NUM) >> PHASE_ZMAX_SHIFT; /* < 2^40 */
    if (abs64(w->w_q27[0]) + swing > PATTERN_MAX_Q27) {
        return CPG_E_BLOB_PATTERN;
    }
    if (w->w_q27[0] - swing < lo - slack || w->w_q27[0] + swing > hi + slack) {
        return CPG_E_BLOB_RANGE;
    }
    return CPG_OK;
}

static int check_timing(const cpg_t *c, const cpg_params_t *p)
{
    const int64_t S = c->cfg.substeps, period = p->period_q16;
    const int64_t nh = period * p->osc[0].h_q27; /* Q43, < 2^58 */
    const int64_t ref = (int64_t)SEED_CONST_Q27 << 16 /* 2 pi / 0.70431 */;
    const int64_t max_since = period + period / 4 + (S << 16);
    if (period < ((2 * S) << 16) || max_since > INT32_MAX || 2 * nh < ref || nh > 2 * ref) {
        return CPG_E_BLOB_PERIOD;
    }
    if (p->cross_frac_q27 < 0 || p->cross_frac_q27 > FIX_ONE || ((int64_t)p->cross_steps << 16) > max_since) {
        return CPG_E_BLOB_CROSSING;
    }
    if (c->cfg.layout == (uint8_t)CPG_LAYOUT_TWO_LAYER) {
        const int64_t since = ((int64_t)p->cross_steps << 16)
                              + fix_rshift_round64((int64_t)FIX_ONE - p->cross_frac_q27, FIX_FRAC - 16);
        if (p->since_q16 != since) {
            return CPG_E_BLOB_CROSSING;
        }
    }
    return CPG_OK;
}

static int check_phase(const cpg_cplx_t z)
{
    int64_t m2;
    if (z.re_q27 < -2 * FIX_ONE || z.re_q27 > 2 * FIX_ONE || z.im_q27 < -2 * FIX_ONE || z.im_q27 > 2 * FIX_ONE) {
        return CPG_E_BLOB_PHASE;
    }
    m2 = ((int64_t)z.re_q27 * z.re_q27 + (int64_t)z.im_q27 * z.im_q27) >> FIX_FRAC;
    return abs64(m2 - FIX_ONE) > PHASE_TOL_Q27 ? CPG_E_BLOB_PHASE : CPG_OK;
}

int cpg_check_params(const cpg_t *c, const cpg_params_t *p, int *index)
{
    const unsigned n = c != NULL ? c->cfg.n_joints : 0u;
    const int two_layer = c != NULL && c->cfg.layout == (uint8_t)CPG_LAYOUT_TWO_LAYER;
    unsigned j;
    int rc;
    if (index != NULL) {
        *index = -1;
    }
    if (c == NULL || p == NULL) {
        return CPG_E_NULL;
    }
    if (p->magic != CPG_PARAMS_MAGIC) {
        return CPG_E_BLOB;
    }
    if (p->version != CPG_PARAMS_VERSION) {
        return CPG_E_BLOB_VERSION;
    }
    if (p->check != fletcher32(p)) {
        return CPG_E_BLOB_CHECKSUM;
    }
    if (p->layout != c->cfg.layout) {
        return CPG_E_BLOB_LAYOUT;
    }
    if (p->n_joints != c->cfg.n_joints) {
        return CPG_E_BLOB_JOINTS;
    }
    if (p->n_harmonics != c->cfg.n_harmonics) {
        return CPG_E_BLOB_HARMONICS;
    }
    if (p->step_us != c->step_us) {
        return CPG_E_BLOB_STEP;
    }
    if (!all_zero(p->reserved, sizeof p->reserved)
        || (!two_layer && (p->since_q16 != 0 || p->phase.re_q27 != FIX_ONE || p->phase.im_q27 != 0))) {
        return CPG_E_BLOB_UNUSED;
    }
    for (j = 0u; j < (unsigned)CPG_MAX_JOINTS; j++) {
        const unsigned used_w = j < n && two_layer ? 1u + 2u * c->cfg.n_harmonics : 0u;
        if ((j >= n && !all_zero(&p->osc[j], sizeof p->osc[j]))
            || !all_zero(&p->pattern[j].w_q27[used_w], (CPG_PATTERN_NW - used_w) * sizeof(int32_t))) {
            if (index != NULL) {
                *index = (int)j;
            }
            return CPG_E_BLOB_UNUSED;
        }
    }
    for (j = 0u; j < n; j++) {
        rc = check_osc(c, &p->osc[j]);
        if (rc == CPG_OK && two_layer) {
            rc = check_pattern(c, j, &p->pattern[j]);
        }
        if (rc != CPG_OK) {
            if (index != NULL) {
                *index = (int)j;
            }
            return rc;
        }
    }
    rc = check_timing(c, p);
    if (rc == CPG_OK && two_layer) {
        rc = check_phase(p->phase);
    }
    return rc;
}

int cpg_import(cpg_t *c, const cpg_params_t *p)
{
    unsigned j;
    const int rc = cpg_check_params(c, p, NULL);
    if (rc != CPG_OK) {
        return rc;
    }
    reset_learning(c);
    for (j = 0u; j < c->cfg.n_joints; j++) {
        c->osc[j] = p->osc[j];
        cpg_osc_cross_init(&c->cross[j], cpg_osc_output(&c->osc[j]));
        c->k_q27[j] = 0;
        c->jstage[j] = (uint8_t)CPG_STAGE_DONE;
        c->pattern[j] = p->pattern[j];
    }
    /* oscillator 0's last crossing was cross_steps steps (and a fraction) ago: its next period is
     * measured exactly */
    c->cross[0].period_q16 = p->period_q16;
    c->cross[0].crossings = 1u;
    c->cross[0].steps = p->cross_steps;
    c->cross[0].frac_q27 = p->cross_frac_q27;
    if (c->cfg.layout == (uint8_t)CPG_LAYOUT_TWO_LAYER) {
        /* the readout phase: since_q16 steps after the generator's last crossing */
        c->since_cross_q16 = p->since_q16;
        cpg_phase_set_period(&c->phase, &c->fx, p->period_q16, c->cfg.substeps);
        c->phase.z = p->phase;
    }
    c->blend_q27 = FIX_ONE;
    c->stage = (uint8_t)CPG_STAGE_DONE;
    c->teacher_needed = 0u;
    c->have_params = 1u;
    c->mode = (uint8_t)CPG_MODE_IDLE;
    return CPG_OK;
}

const char *cpg_strerror(int rc)
{
    switch (rc) {
    case CPG_OK: return "ok";
    case CPG_E_NULL: return "a NULL pointer argument";
    case CPG_E_JOINTS: return "joint count not in 1..CPG_MAX_JOINTS, or the rhythm joint is not one of them";
    case CPG_E_HARMONICS: return "readout harmonics out of range";
    case CPG_E_TIMING: return "tick, sub-steps or tau1 give an invalid oscillator step";
    case CPG_E_LIMITS: return "a joint's lower limit is above its upper limit";
    case CPG_E_PARAM: return "a gain, tau1 or schedule parameter is out of range";
    case CPG_E_STATE: return "command not valid in the current mode";
    case CPG_E_BLOB: return "not a CPG parameter blob (bad magic)";
    case CPG_E_LAYOUT: return "unknown layout";
    case CPG_E_BLOB_VERSION: return "parameter blob of another format version";
    case CPG_E_BLOB_CHECKSUM: return "parameter blob checksum mismatch (corrupt)";
    case CPG_E_BLOB_LAYOUT: return "parameters learned with the other CPG layout";
    case CPG_E_BLOB_JOINTS: return "parameters learned for another number of joints";
    case CPG_E_BLOB_HARMONICS: return "parameters learned with another number of readout harmonics";
    case CPG_E_BLOB_STEP: return "parameters learned with another oscillator sub-step";
    case CPG_E_BLOB_UNUSED: return "reserved bytes or entries the layout does not use are not zero";
    case CPG_E_BLOB_TAU: return "an oscillator's tau1 is outside 0.005..4 s or its step h = dt/tau1 above 1/2";
    case CPG_E_BLOB_STATE: return "an oscillator state is outside the bounds that keep its arithmetic in range";
    case CPG_E_BLOB_PERIOD: return "the oscillator period is missing, shorter than two ticks, too long to count, or not the one of its tau1";
    case CPG_E_BLOB_CROSSING: return "the crossing detector's state disagrees with the period or the phase";
    case CPG_E_BLOB_PHASE: return "the readout phase is off the unit circle";
    case CPG_E_BLOB_PATTERN: return "readout weights beyond the bound that keeps the readout in Q4.27 range";
    case CPG_E_BLOB_RANGE: return "a readout would swing far beyond its joint's limits";
    default: return "unknown error code";
    }
}
