/*
 * cpg_internal.h - what the files of the CPG network share; not part of the API (cpg.h is).
 *
 *   cpg.c          configuration, init, commands, cpg_tick's dispatch, status, error strings
 *   cpg_twolayer.c CPG_LAYOUT_TWO_LAYER: the generator's stages, the teacher seed, its tick
 *   cpg_perjoint.c CPG_LAYOUT_PER_JOINT: each oscillator's stages, its tick
 *   cpg_params.c   the learned-parameter blob: export, the import checks, import
 *
 * The helpers both ticks call every tick or sub-step are static inline here, so each layout's
 * file inlines them as the single file did.
 */
#ifndef CPG_INTERNAL_H
#define CPG_INTERNAL_H

#include "cpg.h"

#define CPG_HALF_PI_Q27 210828714
#define CPG_EMA_SHIFT 8u                           /* teacher statistics: EMA over 256 ticks */
#define CPG_F_LIMIT_Q27 ((int32_t)4 << FIX_FRAC)   /* forcing clamp */
/* 2 pi / 0.70431 = 8.92112: the closed form's sub-steps per period times h (cpg_twolayer.c seeds
 * the generator with it; cpg_params.c checks an imported period against it) */
#define CPG_SEED_CONST_Q27 1197391000 /* 8.92112 * 2^27 */

/* cpg.c: every learning state back to its start (cpg_init, cpg_learn, cpg_import) */
void cpg_reset_learning(cpg_t *c);
/* One tick of a running (not IDLE) network, by layout; teach may be NULL (cpg.h, cpg_tick). */
void cpg_tick_two_layer(cpg_t *c, const int32_t *teach, int32_t *out);
void cpg_tick_per_joint(cpg_t *c, const int32_t *teach, int32_t *out);

/* forcing of sub-step s (1..S): the previous sample plus s/S of the step to the current one */
static inline int32_t cpg_forcing_at(const cpg_t *c, unsigned j, unsigned s)
{
    const int64_t diff = (int64_t)c->f_cur_q27[j] - c->f_prev_q27[j];
    const int64_t frac = (int64_t)s * c->inv_sub_q27; /* s/S <= 1 */
    return (int32_t)((int64_t)c->f_prev_q27[j] + fix_rshift_round64(diff * frac, FIX_FRAC));
}

/* EMA shift for the n-th sample: a running mean (rate ~1/n, rounded to a power of two) while
 * warming up, then a fixed EMA over 2^CPG_EMA_SHIFT ticks */
static inline unsigned cpg_ema_shift(uint32_t n)
{
    unsigned sh = 0u;
    while (sh < CPG_EMA_SHIFT && ((uint32_t)2 << sh) <= n) {
        sh++;
    }
    return sh;
}

/* teacher offset (EMA) and mean absolute deviation of joint j's sample q */
static inline void cpg_teacher_stats(cpg_t *c, unsigned j, int32_t q)
{
    fix_ctx_t *fx = &c->fx;
    const unsigned sh = cpg_ema_shift(c->n_samples);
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

#endif /* CPG_INTERNAL_H */
