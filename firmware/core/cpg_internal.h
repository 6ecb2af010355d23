/*
 * cpg_internal.h - what the files of the CPG network share; not part of the API (cpg.h is).
 *
 *   cpg.c          configuration, init, commands, cpg_tick's dispatch, status, error strings
 *   cpg_twolayer.c CPG_LAYOUT_TWO_LAYER: the generator's stages, the teacher seed, its tick
 *   cpg_perjoint.c CPG_LAYOUT_PER_JOINT: each oscillator's stages, its tick
 *   cpg_params.c   the learned-parameter blob: export, the import checks, import
 *
 * The one helper both ticks call every sub-step (cpg_forcing_at) is static inline here, so each
 * layout's file inlines it as the single file did.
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

/* cpg.c: teacher offset (EMA) and mean absolute deviation of joint j's sample q (both layouts'
 * ticks; one out-of-line copy, as in the single file: inlined into both it cost the M0 1.6 KB of
 * flash and 100 bytes of stack) */
void cpg_teacher_stats(cpg_t *c, unsigned j, int32_t q);

#endif /* CPG_INTERNAL_H */
