/* cpg_pattern.c - phase rotor and adaptive Fourier readout (see cpg_pattern.h). */
#include "cpg_pattern.h"

#define TWO_PI_Q27 843314857   /* 2 pi in Q4.27 */
#define PI_Q27 421657428       /* pi in Q4.27 */
#define HALF_RAD_Q27 ((int32_t)1 << 26)

cpg_cplx_t cpg_cplx_mul(fix_ctx_t *ctx, cpg_cplx_t a, cpg_cplx_t b)
{
    cpg_cplx_t r;
    r.re_q27 = fix_sat(ctx, fix_rshift_round64((int64_t)a.re_q27 * b.re_q27 - (int64_t)a.im_q27 * b.im_q27, FIX_FRAC));
    r.im_q27 = fix_sat(ctx, fix_rshift_round64((int64_t)a.re_q27 * b.im_q27 + (int64_t)a.im_q27 * b.re_q27, FIX_FRAC));
    return r;
}

cpg_cplx_t cpg_cplx_renorm(fix_ctx_t *ctx, cpg_cplx_t z)
{
    const int64_t m2 = fix_rshift_round64((int64_t)z.re_q27 * z.re_q27 + (int64_t)z.im_q27 * z.im_q27, FIX_FRAC);
    const int32_t g = fix_sat(ctx, fix_rshift_round64((int64_t)3 * FIX_ONE - m2, 1)); /* (3 - |z|^2)/2 */
    cpg_cplx_t r;
    r.re_q27 = fix_mul(ctx, z.re_q27, g);
    r.im_q27 = fix_mul(ctx, z.im_q27, g);
    return r;
}

/* angle into (-pi, pi] */
static int64_t wrap_angle(int64_t a)
{
    while (a > PI_Q27) {
        a -= TWO_PI_Q27;
    }
    while (a <= -PI_Q27) {
        a += TWO_PI_Q27;
    }
    return a;
}

cpg_cplx_t cpg_cplx_expi(fix_ctx_t *ctx, int32_t a_q27)
{
    const int64_t w = wrap_angle(a_q27);
    int64_t a = w;
    unsigned k = 0u;
    cpg_cplx_t z;
    /* halve down to |a| <= 0.5 (at most 3 times from pi), then square back up */
    while (a > HALF_RAD_Q27 || a < -HALF_RAD_Q27) {
        k++;
        a = fix_rshift_round64(w, k);
    }
    fix_cos_sin_small(ctx, (int32_t)a, &z.re_q27, &z.im_q27);
    while (k > 0u) {
        z = cpg_cplx_renorm(ctx, cpg_cplx_mul(ctx, z, z));
        k--;
    }
    return z;
}

void cpg_phase_init(cpg_phase_t *p)
{
    p->z.re_q27 = FIX_ONE;
    p->z.im_q27 = 0;
    p->rot_tick.re_q27 = FIX_ONE;
    p->rot_tick.im_q27 = 0;
    p->dphi_step_q27 = 0;
    p->period_q16 = 0;
}

void cpg_phase_set_period(cpg_phase_t *p, fix_ctx_t *ctx, int32_t period_q16, unsigned substeps)
{
    int64_t a;
    if (period_q16 <= ((int32_t)1 << 16)) {
        return; /* not a usable period (< 1 step) */
    }
    p->period_q16 = period_q16;
    /* dphi = 2 pi / period: (2 pi in Q27 * 2^16) / period in Q16 */
    p->dphi_step_q27 = fix_div_s64_u32(ctx, (int64_t)TWO_PI_Q27 << 16, (uint32_t)period_q16);
    a = wrap_angle((int64_t)p->dphi_step_q27 * (int64_t)substeps);
    p->rot_tick = cpg_cplx_expi(ctx, (int32_t)a);
}

void cpg_phase_sync(cpg_phase_t *p, fix_ctx_t *ctx, int32_t since_q16)
{
    int64_t a = fix_rshift_round64((int64_t)p->dphi_step_q27 * since_q16, 16);
    p->z = cpg_cplx_expi(ctx, (int32_t)wrap_angle(a));
}

void cpg_phase_advance(cpg_phase_t *p, fix_ctx_t *ctx)
{
    p->z = cpg_cplx_renorm(ctx, cpg_cplx_mul(ctx, p->z, p->rot_tick));
}

void cpg_pattern_init(cpg_pattern_t *p, int32_t offset_q27)
{
    unsigned i;
    p->w_q27[0] = offset_q27;
    for (i = 1u; i < CPG_PATTERN_NW; i++) {
        p->w_q27[i] = 0;
    }
}

void cpg_pattern_basis(fix_ctx_t *ctx, cpg_cplx_t z, unsigned nh, cpg_cplx_t *zk)
{
    unsigned k;
    if (nh == 0u) {
        return;
    }
    zk[0] = z;
    for (k = 1u; k < nh; k++) {
        zk[k] = cpg_cplx_mul(ctx, zk[k - 1u], z);
    }
}

int32_t cpg_pattern_eval(fix_ctx_t *ctx, const cpg_pattern_t *p, unsigned nh, const cpg_cplx_t *zk)
{
    int64_t acc = (int64_t)p->w_q27[0] * FIX_ONE; /* not <<: the offset may be negative */
    unsigned k;
    for (k = 0u; k < nh; k++) {
        acc += (int64_t)p->w_q27[2u * k + 1u] * zk[k].re_q27;
        acc += (int64_t)p->w_q27[2u * k + 2u] * zk[k].im_q27;
    }
    return fix_sat(ctx, fix_rshift_round64(acc, FIX_FRAC));
}

int32_t cpg_pattern_slope(fix_ctx_t *ctx, const cpg_pattern_t *p, unsigned nh, const cpg_cplx_t *zk)
{
    int64_t acc = 0;
    unsigned k;
    for (k = 0u; k < nh; k++) {
        /* d/dphi (a cos k phi + b sin k phi) = k (b cos k phi - a sin k phi) */
        const int64_t t = (int64_t)p->w_q27[2u * k + 2u] * zk[k].re_q27
                          - (int64_t)p->w_q27[2u * k + 1u] * zk[k].im_q27;
        acc += fix_rshift_round64(t, FIX_FRAC) * (int64_t)(k + 1u);
    }
    return fix_sat(ctx, acc);
}

void cpg_pattern_learn(fix_ctx_t *ctx, cpg_pattern_t *p, unsigned nh, const cpg_cplx_t *zk,
                       int32_t g_q27)
{
    unsigned k;
    p->w_q27[0] = fix_add(ctx, p->w_q27[0], g_q27);
    for (k = 0u; k < nh; k++) {
        p->w_q27[2u * k + 1u] = fix_mac(ctx, p->w_q27[2u * k + 1u], g_q27, zk[k].re_q27);
        p->w_q27[2u * k + 2u] = fix_mac(ctx, p->w_q27[2u * k + 2u], g_q27, zk[k].im_q27);
    }
}
