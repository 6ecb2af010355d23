/* fix.c - Q4.27 fixed-point arithmetic (see fix.h for format, rounding and overflow rules). */
#include "fix.h"

void fix_ctx_init(fix_ctx_t *ctx) { ctx->overflow = 0u; }

static int16_t sat16(fix_ctx_t *ctx, int64_t v)
{
    if (v > (int64_t)INT16_MAX) {
        fix_count_overflow(ctx);
        return INT16_MAX;
    }
    if (v < (int64_t)INT16_MIN) {
        fix_count_overflow(ctx);
        return INT16_MIN;
    }
    return (int16_t)v;
}

unsigned fix_clz32(uint32_t x)
{
    unsigned n = 0u;
    if (x == 0u) {
        return 32u;
    }
    if ((x & 0xFFFF0000u) == 0u) { n += 16u; x <<= 16; }
    if ((x & 0xFF000000u) == 0u) { n += 8u; x <<= 8; }
    if ((x & 0xF0000000u) == 0u) { n += 4u; x <<= 4; }
    if ((x & 0xC0000000u) == 0u) { n += 2u; x <<= 2; }
    if ((x & 0x80000000u) == 0u) { n += 1u; }
    return n;
}

/* Shift a nonzero magnitude so its top bit lands on bit 29 (Q1.30 value in [0.5, 1)), rounding
 * when shifting right. *p gets the index of the original top bit. */
static int64_t norm_q30(uint64_t mag, int *p)
{
    int top = 63 - (int)(mag >> 32 ? fix_clz32((uint32_t)(mag >> 32)) : 32u + fix_clz32((uint32_t)mag));
    int64_t m;
    *p = top;
    if (top > 29) {
        m = fix_rshift_round64((int64_t)mag, (unsigned)(top - 29));
    } else {
        m = (int64_t)(mag << (unsigned)(29 - top));
    }
    return m;
}

/* 1/m for m in [0.5, 1] (Q1.30 in, Q.30 out in (2^30, 2^31]): seed 48/17 - 32/17 m (max relative
 * error 1/17), then Newton y <- y (2 - m y), error squared each step. */
static int64_t recip_q30(int64_t m)
{
    int64_t y = 3031741621LL - ((2021161081LL * m) >> 30); /* 48/17, 32/17 in Q30 */
    int i;
    for (i = 0; i < FIX_RECIP_STEPS; i++) {
        int64_t t = fix_rshift_round64(m * y, 30);                       /* m y, ~1 */
        y = fix_rshift_round64(y * (((int64_t)2 << 30) - t), 30);        /* y (2 - m y) */
    }
    return y;
}

int32_t fix_recip(fix_ctx_t *ctx, int32_t x)
{
    return fix_div(ctx, FIX_ONE, x);
}

int32_t fix_div(fix_ctx_t *ctx, int32_t n, int32_t d)
{
    int p;
    int64_t m, y, q;
    int neg = 0;
    uint64_t mag;
    if (d == 0) {
        fix_count_overflow(ctx);
        return n >= 0 ? INT32_MAX : INT32_MIN;
    }
    if (d < 0) {
        neg = 1;
        mag = (uint64_t)(-(int64_t)d);
    } else {
        mag = (uint64_t)d;
    }
    m = norm_q30(mag, &p);                  /* |d| = (m / 2^30) * 2^(p + 1) * 2^-27 */
    y = recip_q30(m);                       /* 2^30 / m, Q30 */
    /* n / d in Q27 = n * y * 2^(-4 - p); y <= 2^31, |n| <= 2^31 so the product fits. */
    q = (int64_t)n * y;
    q = fix_rshift_round64(q, (unsigned)(4 + p));
    return fix_sat(ctx, neg ? -q : q);
}

int32_t fix_div_s64_u32(fix_ctx_t *ctx, int64_t num, uint32_t den)
{
    int p, t = 0;
    int64_t m, y, q;
    uint64_t mag;
    int neg = num < 0;
    if (den == 0u) {
        fix_count_overflow(ctx);
        return neg ? INT32_MIN : INT32_MAX;
    }
    mag = neg ? (uint64_t)0 - (uint64_t)num : (uint64_t)num;
    while ((mag >> t) >= ((uint64_t)1 << 31)) {
        t++;
    }
    if (t > 0) {
        mag = (mag + ((uint64_t)1 << (t - 1))) >> t;
    }
    m = norm_q30((uint64_t)den, &p); /* den = m * 2^(p - 29) */
    y = recip_q30(m);                /* 2^60 / m */
    /* num / den = mag * 2^t * y * 2^(29 - p) / 2^60 */
    q = (int64_t)mag * y;            /* < 2^62 */
    if (31 + p - t > 0) {
        q = fix_rshift_round64(q, (unsigned)(31 + p - t));
    } else {
        unsigned sh = (unsigned)(t - 31 - p);
        if (sh > 30u || q > (INT64_MAX >> sh)) {
            fix_count_overflow(ctx);
            return neg ? INT32_MIN : INT32_MAX;
        }
        q = q << sh;
    }
    return fix_sat(ctx, neg ? -q : q);
}

int32_t fix_ratio_u64(fix_ctx_t *ctx, uint64_t a, uint64_t b)
{
    while (a >= ((uint64_t)1 << 31) || b >= ((uint64_t)1 << 31)) {
        a = (a + 1u) >> 1;
        b = (b + 1u) >> 1;
    }
    if (b == 0u) {
        fix_count_overflow(ctx);
        return INT32_MAX;
    }
    return fix_div(ctx, (int32_t)a, (int32_t)b);
}

/* 1/sqrt(r) for r in [0.25, 1) in Q30, result in Q30 (1, 2]: quadratic seed (max relative error
 * 6.2 %) then three Newton steps z <- z (3 - r z^2) / 2 (errors 5.6e-3, 4.7e-5, 3e-9). */
static int64_t rsqrt_q30(int64_t r)
{
    int64_t z = 2661116044LL + ((-2925831361LL * r) >> 30) + ((((1368404218LL * r) >> 30) * r) >> 30);
    int i;
    for (i = 0; i < 3; i++) {
        int64_t z2 = fix_rshift_round64(z * z, 30);
        int64_t rz2 = fix_rshift_round64(r * z2, 30);
        z = fix_rshift_round64(z * ((int64_t)3 * ((int64_t)1 << 30) - rz2), 31);
    }
    return z;
}

int32_t fix_unit_ratio(fix_ctx_t *ctx, int32_t d, int32_t y)
{
    uint64_t ad = (uint64_t)(d < 0 ? -(int64_t)d : (int64_t)d);
    uint64_t ay = (uint64_t)(y < 0 ? -(int64_t)y : (int64_t)y);
    uint64_t mx = ad > ay ? ad : ay;
    (void)ctx; /* cannot overflow: the result is in [-1, 1] */
    int p, sh;
    int64_t D, Y, r, z, s;
    if (mx == 0u) {
        return 0;
    }
    (void)norm_q30(mx, &p);
    sh = 29 - p; /* common power-of-two scaling: max(|D|, |Y|) in [0.5, 1) (Q30) */
    if (sh >= 0) {
        D = (int64_t)(ad << (unsigned)sh);
        Y = (int64_t)(ay << (unsigned)sh);
    } else {
        D = fix_rshift_round64((int64_t)ad, (unsigned)-sh);
        Y = fix_rshift_round64((int64_t)ay, (unsigned)-sh);
    }
    r = fix_rshift_round64(D * D + Y * Y, 30); /* [0.25, 2) */
    if (r >= ((int64_t)1 << 30)) {
        z = rsqrt_q30(fix_rshift_round64(r, 2)) >> 1; /* 1/sqrt(r) = (1/sqrt(r/4)) / 2 */
    } else {
        z = rsqrt_q30(r);
    }
    s = fix_rshift_round64(D * z, 33); /* Q30 * Q30 -> Q27 */
    if (s > FIX_ONE) {
        s = FIX_ONE; /* rounding can overshoot 1 by an LSB */
    }
    return (int32_t)(d < 0 ? -s : s);
}

void fix_cos_sin_small(fix_ctx_t *ctx, int32_t a_q27, int32_t *c, int32_t *s)
{
    /* Taylor to a^10 / a^11 in Q30 (Horner in a^2): truncation < 2.1e-9 (cos), 1.6e-10 (sin)
     * for |a| <= 1. Coefficients 1/k! in Q30. */
    static const int64_t inv_fact[12] = {
        1073741824LL, 1073741824LL, 536870912LL, 178956971LL, 44739243LL, 8947849LL,
        1491308LL, 213044LL, 26631LL, 2959LL, 296LL, 27LL};
    int64_t a, a2, pc, ps;
    int k;
    if (a_q27 > FIX_ONE || a_q27 < -FIX_ONE) {
        fix_count_overflow(ctx);
        a_q27 = fix_clamp(a_q27, -FIX_ONE, FIX_ONE);
    }
    a = (int64_t)a_q27 * 8; /* Q30 (a multiply: shifting a negative value left is UB) */
    a2 = fix_rshift_round64(a * a, 30);
    pc = inv_fact[10];
    for (k = 8; k >= 0; k -= 2) {
        pc = inv_fact[k] - fix_rshift_round64(a2 * pc, 30);
    }
    ps = inv_fact[11];
    for (k = 9; k >= 1; k -= 2) {
        ps = inv_fact[k] - fix_rshift_round64(a2 * ps, 30);
    }
    ps = fix_rshift_round64(a * ps, 30);
    *c = (int32_t)fix_rshift_round64(pc, 3);
    *s = (int32_t)fix_rshift_round64(ps, 3);
}

/* Bus conversions. from-bus multiplies by 2^27/10^n held with 32 (resp. 28) extra fraction bits:
 * the exact quotient raw*2^27/10^n is never within 8e-4 LSB of a rounding tie (its fraction is a
 * multiple of 1/625 or 1/125), far more than the constant's error, so the result is the exactly
 * rounded quotient. to-bus is exact integer arithmetic: round(x * 10^n / 2^27). */
#define POS_FROM_BUS_Q32 57646075230342LL   /* 2^27/1e4 * 2^32 = 13421.7728 * 2^32 */
#define VEL_FROM_BUS_Q28 36028797018964LL   /* 2^27/1e3 * 2^28 = 134217.728 * 2^28 */

int32_t fix_from_pos_bus(fix_ctx_t *ctx, int16_t raw)
{
    return fix_sat(ctx, fix_rshift_round64((int64_t)raw * POS_FROM_BUS_Q32, 32));
}

int16_t fix_to_pos_bus(fix_ctx_t *ctx, int32_t rad_q27)
{
    return sat16(ctx, fix_rshift_round64((int64_t)rad_q27 * 10000, FIX_FRAC));
}

int32_t fix_from_vel_bus(fix_ctx_t *ctx, int16_t raw)
{
    return fix_sat(ctx, fix_rshift_round64((int64_t)raw * VEL_FROM_BUS_Q28, 28));
}

int16_t fix_to_vel_bus(fix_ctx_t *ctx, int32_t rad_s_q27)
{
    return sat16(ctx, fix_rshift_round64((int64_t)rad_s_q27 * 1000, FIX_FRAC));
}

int32_t fix_from_eff_bus(fix_ctx_t *ctx, int16_t raw) { return fix_from_vel_bus(ctx, raw); }

int16_t fix_to_eff_bus(fix_ctx_t *ctx, int32_t nm_q27) { return fix_to_vel_bus(ctx, nm_q27); }
