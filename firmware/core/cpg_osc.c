/* cpg_osc.c - adaptive Matsuoka oscillator, forward Euler in Q4.27 (equations in cpg_osc.h). */
#include "cpg_osc.h"

/* h stays inside (H_MIN, H_MAX): above 0.5 the Euler step is no longer a faithful oscillator,
 * below 2^-17 (tau1 > 7600 steps) the frequency state has too few bits. */
#define H_MIN ((int32_t)1 << 10)
#define H_MAX ((int32_t)1 << 26)

static int32_t pos(int32_t x) { return x > 0 ? x : 0; }

void cpg_osc_init(cpg_osc_t *o, int32_t h_q27)
{
    o->ue_q27 = (int32_t)1 << 24; /* 0.125: breaks the symmetry of the neuron pair */
    o->uf_q27 = 0;
    o->ve_q27 = 0;
    o->vf_q27 = 0;
    o->h_q27 = fix_clamp(h_q27, H_MIN, H_MAX);
}

int32_t cpg_osc_output(const cpg_osc_t *o) { return pos(o->ue_q27) - pos(o->uf_q27); }

int32_t cpg_osc_step(cpg_osc_t *o, fix_ctx_t *ctx, const cpg_osc_coef_t *k, int32_t kf_q27,
                     int adapt)
{
    const int32_t pe = pos(o->ue_q27), pf = pos(o->uf_q27);
    const int32_t h = o->h_q27;
    const int64_t half_kf = fix_rshift_round64((int64_t)kf_q27, 1);
    /* right-hand sides, each product rounded once, summed in 64 bits, saturated once */
    const int32_t due = fix_sat(ctx, (int64_t)k->u0_q27 - o->ue_q27
                                         - fix_rshift_round64((int64_t)k->beta_q27 * o->ve_q27, FIX_FRAC)
                                         - fix_rshift_round64((int64_t)k->w_q27 * pf, FIX_FRAC) + half_kf);
    const int32_t duf = fix_sat(ctx, (int64_t)k->u0_q27 - o->uf_q27
                                         - fix_rshift_round64((int64_t)k->beta_q27 * o->vf_q27, FIX_FRAC)
                                         - fix_rshift_round64((int64_t)k->w_q27 * pe, FIX_FRAC) - half_kf);
    const int32_t dve = fix_sub(ctx, pe, o->ve_q27);
    const int32_t dvf = fix_sub(ctx, pf, o->vf_q27);
    if (adapt && kf_q27 != 0) {
        /* tau1' = K F s  =>  h += -h^2 K F s (chain rule on h = dt/tau1; no division) */
        const int32_t s = fix_unit_ratio(ctx, fix_sub(ctx, o->ve_q27, o->vf_q27), pe - pf);
        const int32_t t = fix_mul(ctx, h, fix_mul(ctx, h, fix_mul(ctx, kf_q27, s)));
        o->h_q27 = fix_clamp(fix_sub(ctx, h, t), H_MIN, H_MAX);
    }
    o->ue_q27 = fix_mac(ctx, o->ue_q27, h, due);
    o->uf_q27 = fix_mac(ctx, o->uf_q27, h, duf);
    /* tau2 = 2 tau1: the v states move at h/2 */
    o->ve_q27 = fix_sat(ctx, (int64_t)o->ve_q27 + fix_rshift_round64((int64_t)h * dve, FIX_FRAC + 1));
    o->vf_q27 = fix_sat(ctx, (int64_t)o->vf_q27 + fix_rshift_round64((int64_t)h * dvf, FIX_FRAC + 1));
    return cpg_osc_output(o);
}

void cpg_osc_cross_init(cpg_osc_cross_t *x, int32_t y_q27)
{
    x->y_prev_q27 = y_q27;
    x->frac_q27 = FIX_ONE;
    x->steps = 0u;
    x->h_sum = 0;
    x->period_q16 = 0;
    x->h_mean_q27 = 0;
    x->crossings = 0u;
}

int cpg_osc_cross_update(cpg_osc_cross_t *x, fix_ctx_t *ctx, int32_t y_q27, int32_t h_q27)
{
    int hit = 0;
    x->steps++;
    x->h_sum += h_q27;
    if (x->y_prev_q27 < 0 && y_q27 >= 0) {
        /* linear interpolation inside the step: the crossing is at (steps - 1 + f) after the
         * previous crossing's step, f = -y0 / (y1 - y0) in (0, 1] */
        const int32_t f = fix_div(ctx, -x->y_prev_q27, fix_sub(ctx, y_q27, x->y_prev_q27));
        if (x->crossings > 0u) {
            const int64_t per = ((int64_t)x->steps << 16)
                                + fix_rshift_round64((int64_t)f - x->frac_q27, FIX_FRAC - 16);
            x->period_q16 = fix_sat(ctx, per);
            x->h_mean_q27 = fix_div_s64_u32(ctx, x->h_sum, x->steps);
        }
        if (x->crossings != UINT32_MAX) {
            x->crossings++;
        }
        x->frac_q27 = f;
        x->steps = 0u;
        x->h_sum = 0;
        hit = 1;
    }
    x->y_prev_q27 = y_q27;
    return hit;
}
