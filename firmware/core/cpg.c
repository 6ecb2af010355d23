/* cpg.c - the CPG network: configuration checks, init, commands, the tick's dispatch to the
 * layouts (cpg_twolayer.c, cpg_perjoint.c), status and error strings (see cpg.h; the parameter
 * blob is cpg_params.c). */
#include "cpg.h"
#include "cpg_internal.h"

#include <stddef.h>
#include <string.h>

#define Q27(num, den) ((int32_t)(((int64_t)(num) << FIX_FRAC) / (den))) /* constant ratio */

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
        cfg->lim_lo_q27[j] = -CPG_HALF_PI_Q27;
        cfg->lim_hi_q27[j] = CPG_HALF_PI_Q27;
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

/* EMA shift for the n-th sample: a running mean (rate ~1/n, rounded to a power of two) while
 * warming up, then a fixed EMA over 2^CPG_EMA_SHIFT ticks */
static unsigned ema_shift(uint32_t n)
{
    unsigned sh = 0u;
    while (sh < CPG_EMA_SHIFT && ((uint32_t)2 << sh) <= n) {
        sh++;
    }
    return sh;
}

/* teacher offset (EMA) and mean absolute deviation of joint j's sample q (cpg_internal.h) */
void cpg_teacher_stats(cpg_t *c, unsigned j, int32_t q)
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

void cpg_reset_learning(cpg_t *c)
{
    unsigned j;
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
    cpg_reset_learning(c);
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
    cpg_reset_learning(c);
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
        cpg_tick_two_layer(c, teach_q27, out_q27);
    } else {
        cpg_tick_per_joint(c, teach_q27, out_q27);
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
