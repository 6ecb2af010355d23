/* cpg_twolayer.c - CPG_LAYOUT_TWO_LAYER (cpg.h): one adaptive rhythm generator, a Fourier readout
 * per joint on its phase; the stages ADAPT (with the teacher-period seed) -> SNAP -> ANNEAL ->
 * RELEASED -> TRIM -> RELEASED -> DONE, and the tick. */
#include "cpg.h"
#include "cpg_internal.h"

#include <stddef.h>

#define BLEND_TICKS_SHIFT 6u  /* teacher -> readout output blend over 64 ticks */
#define PROBE_SKIP 3u         /* probe crossings ignored while it settles on its limit cycle */
#define PROBE_CYCLES 2u       /* probe periods measured (an unforced oscillator repeats to ~1e-6) */
#define SETTLE_ABSORB 4       /* final settle: LMS time constants at full rate ... */
#define LMS_FINE_SHIFT 2u     /* ... then the rate / 4 ... */
#define SETTLE_END 36         /* ... until 4 + 8 * 4 time constants in all */

/* ---------------------------------------------------------------- two-layer cycle logic */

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

/* Teacher period from the upward zero crossings of the normalised rhythm signal (armed below
 * -1/2, so harmonics do not add crossings), interpolated inside the tick. When two consecutive
 * periods agree within 1/16, seed the generator: h = (2 pi / 0.70431) / N (N = period in
 * sub-steps; 2 pi / 0.70431 = 8.92112 is the closed form's steps-per-period times h). */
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
                        const int32_t h = fix_div_s64_u32(fx, (int64_t)CPG_SEED_CONST_Q27 << 16, (uint32_t)nsteps);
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

void cpg_tick_two_layer(cpg_t *c, const int32_t *teach, int32_t *out)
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
            cpg_teacher_stats(c, j, qv[j]);
        }
        y = cpg_pattern_eval(fx, &c->pattern[j], nh, zk);
        if (j == r) {
            y_rhythm = y;
        }
        if (have) {
            const int32_t e = fix_sub(fx, qv[j], y);
            c->eabs_q27[j] = fix_add(fx, c->eabs_q27[j], fix_shr(fix_sub(fx, fix_abs(fx, e), c->eabs_q27[j]), CPG_EMA_SHIFT));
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
            const int32_t amp = fix_mul(fx, c->mad_q27[r], CPG_HALF_PI_Q27);
            c->f_gain_q27 = amp > (FIX_ONE >> 4) ? fix_div(fx, FIX_ONE, amp) : 0;
            c->f_cur_q27[0] = fix_clamp(fix_mul(fx, fix_sub(fx, qv[r], c->mean_q27[r]), c->f_gain_q27),
                                        -CPG_F_LIMIT_Q27, CPG_F_LIMIT_Q27);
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
            c->f_cur_q27[0] = fix_clamp(f, -CPG_F_LIMIT_Q27, CPG_F_LIMIT_Q27);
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
        const int32_t kf = k != 0 ? fix_mul(fx, k, cpg_forcing_at(c, 0u, s)) : 0;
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
