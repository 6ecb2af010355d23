/*
 * fix.h - Q4.27 fixed-point arithmetic for the cpgwalk controller core.
 *
 * Format:   a value x is stored as the int32_t round(x * 2^27) ("Q4.27": sign, 4 integer bits,
 *           27 fraction bits). Range [-16, 16 - 2^-27], resolution 2^-27 = 7.45e-9.
 * Products: formed exactly in int64_t, then shifted back.
 * Rounding: every right shift rounds to nearest, ties toward +infinity ((p + 2^(s-1)) >> s).
 *           The core relies on `>>` of a negative int64_t being an arithmetic shift (true for
 *           every compiler we target; checked at compile time below).
 * Overflow: results that do not fit in int32_t saturate to FIX_MAX / FIX_MIN and add one to
 *           ctx->overflow. The counter lives in a caller-owned fix_ctx_t (no globals), wraps
 *           never (it saturates at UINT32_MAX), and is read by the caller.
 *
 * Other Q formats used in the API are named in the identifier: _q27 (Q4.27), _q16 (Q15.16).
 */
#ifndef FIX_H
#define FIX_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define FIX_FRAC 27
#define FIX_ONE ((int32_t)1 << FIX_FRAC)        /* 1.0 in Q4.27 */
#define FIX_HALF ((int32_t)1 << (FIX_FRAC - 1)) /* 0.5 in Q4.27 */
#define FIX_MAX INT32_MAX
#define FIX_MIN INT32_MIN

/* Arithmetic right shift of negative values is implementation-defined in C99; refuse to build
 * on a compiler that does not do it. */
typedef char fix_arith_shift_check[((-8 >> 1) == -4) ? 1 : -1];

/* The small operations are static inline (defined at the end of this header) so a step of the
 * oscillator compiles to straight-line multiplies; FIX_INLINE/FIX_PROTOTYPES_ONLY let a binding
 * generator (sim/base/core.py) read plain prototypes. */
#ifndef FIX_INLINE
#define FIX_INLINE static inline
#endif

/* Saturation bookkeeping, owned by the caller (one per controller instance). */
typedef struct {
    uint32_t overflow; /* number of saturated results since init */
} fix_ctx_t;

void fix_ctx_init(fix_ctx_t *ctx);

/* int64 -> int32 with saturation (counted). */
FIX_INLINE int32_t fix_sat(fix_ctx_t *ctx, int64_t v);
/* round-to-nearest arithmetic right shift of an int64 (shift 1..62), no saturation. */
FIX_INLINE int64_t fix_rshift_round64(int64_t v, unsigned shift);

/* a + b, a - b (saturating). */
FIX_INLINE int32_t fix_add(fix_ctx_t *ctx, int32_t a, int32_t b);
FIX_INLINE int32_t fix_sub(fix_ctx_t *ctx, int32_t a, int32_t b);
/* a * b in Q4.27: round((a*b) / 2^27), saturating. */
FIX_INLINE int32_t fix_mul(fix_ctx_t *ctx, int32_t a, int32_t b);
/* acc + a * b in Q4.27 (the product is rounded once, then added; saturating). */
FIX_INLINE int32_t fix_mac(fix_ctx_t *ctx, int32_t acc, int32_t a, int32_t b);
/* x * 2^-shift rounded (shift 0..31). */
FIX_INLINE int32_t fix_shr(int32_t x, unsigned shift);
FIX_INLINE int32_t fix_abs(fix_ctx_t *ctx, int32_t x);
FIX_INLINE int32_t fix_clamp(int32_t x, int32_t lo, int32_t hi);

/* Number of leading zero bits of a nonzero uint32 (portable, no builtins). */
unsigned fix_clz32(uint32_t x);

/* 1/x in Q4.27 for x > 0: x is normalised to m in [0.5, 1) by shifts, a linear seed is refined by
 * FIX_RECIP_STEPS Newton steps y <- y (2 - m y), then denormalised. Saturates (counted) when
 * 1/x does not fit (x < 1/16) and for x <= 0. Relative error < 2^-24. */
#define FIX_RECIP_STEPS 3
int32_t fix_recip(fix_ctx_t *ctx, int32_t x);
/* n / d (Q4.27 / Q4.27 -> Q4.27), d != 0, by the same normalised Newton reciprocal; saturates
 * (counted) when the quotient does not fit, and for d == 0. */
int32_t fix_div(fix_ctx_t *ctx, int32_t n, int32_t d);
/* round(num / den) for a 64-bit numerator and den > 0 (the numerator is first shifted down to 31
 * significant bits, so the quotient carries ~30 significant bits); saturating. */
int32_t fix_div_s64_u32(fix_ctx_t *ctx, int64_t num, uint32_t den);
/* a / b in Q4.27 for two positive 64-bit quantities of the same unit (both are shifted down to
 * 31 significant bits); saturating. */
int32_t fix_ratio_u64(fix_ctx_t *ctx, uint64_t a, uint64_t b);
/* d / sqrt(d^2 + y^2) in Q4.27 (a value in [-1, 1]); 0 when both are 0. Inputs are scaled by a
 * power of two, then 1/sqrt is found by Newton steps z <- z (3 - r z^2) / 2 from a quadratic seed.
 * No sqrt, no division. */
int32_t fix_unit_ratio(fix_ctx_t *ctx, int32_t d, int32_t y);

/* cos/sin of a small angle a (|a| <= 1 rad) by Taylor polynomials (not a trig call; error < 3e-9):
 * writes Q4.27 cos(a) to *c and sin(a) to *s. Used to build phase rotors, never per substep. */
void fix_cos_sin_small(fix_ctx_t *ctx, int32_t a_q27, int32_t *c, int32_t *s);

/* Bus units (int16 on the wire, see firmware/CONTRACT.md):
 *   position 1e-4 rad/LSB, velocity 1e-3 rad/s/LSB, effort 1e-3 N m/LSB.
 * to-bus conversions round to nearest and saturate to int16 (counted); from-bus conversions are
 * exact-rounded and saturate to Q4.27 (counted; |velocity| or |effort| > 16 does not fit). */
int32_t fix_from_pos_bus(fix_ctx_t *ctx, int16_t raw);   /* -> rad, Q4.27 */
int16_t fix_to_pos_bus(fix_ctx_t *ctx, int32_t rad_q27);
int32_t fix_from_vel_bus(fix_ctx_t *ctx, int16_t raw);   /* -> rad/s, Q4.27 */
int16_t fix_to_vel_bus(fix_ctx_t *ctx, int32_t rad_s_q27);
int32_t fix_from_eff_bus(fix_ctx_t *ctx, int16_t raw);   /* -> N m, Q4.27 */
int16_t fix_to_eff_bus(fix_ctx_t *ctx, int32_t nm_q27);

#ifndef FIX_PROTOTYPES_ONLY
static inline void fix_count_overflow(fix_ctx_t *ctx)
{
    if (ctx->overflow != UINT32_MAX) {
        ctx->overflow++;
    }
}

static inline int32_t fix_sat(fix_ctx_t *ctx, int64_t v)
{
    if (v > (int64_t)INT32_MAX) {
        fix_count_overflow(ctx);
        return INT32_MAX;
    }
    if (v < (int64_t)INT32_MIN) {
        fix_count_overflow(ctx);
        return INT32_MIN;
    }
    return (int32_t)v;
}

/* precondition: |v| < 2^62 (true for every product of two int32 and small sums of them) */
static inline int64_t fix_rshift_round64(int64_t v, unsigned shift)
{
    return (v + ((int64_t)1 << (shift - 1u))) >> shift;
}

static inline int32_t fix_add(fix_ctx_t *ctx, int32_t a, int32_t b) { return fix_sat(ctx, (int64_t)a + b); }

static inline int32_t fix_sub(fix_ctx_t *ctx, int32_t a, int32_t b) { return fix_sat(ctx, (int64_t)a - b); }

static inline int32_t fix_mul(fix_ctx_t *ctx, int32_t a, int32_t b)
{
    return fix_sat(ctx, fix_rshift_round64((int64_t)a * b, FIX_FRAC));
}

static inline int32_t fix_mac(fix_ctx_t *ctx, int32_t acc, int32_t a, int32_t b)
{
    return fix_sat(ctx, (int64_t)acc + fix_rshift_round64((int64_t)a * b, FIX_FRAC));
}

static inline int32_t fix_shr(int32_t x, unsigned shift)
{
    if (shift == 0u) {
        return x;
    }
    return (int32_t)fix_rshift_round64((int64_t)x, shift);
}

static inline int32_t fix_abs(fix_ctx_t *ctx, int32_t x)
{
    if (x >= 0) {
        return x;
    }
    return fix_sat(ctx, -(int64_t)x);
}

static inline int32_t fix_clamp(int32_t x, int32_t lo, int32_t hi)
{
    if (x < lo) {
        return lo;
    }
    if (x > hi) {
        return hi;
    }
    return x;
}
#endif /* FIX_PROTOTYPES_ONLY */

#ifdef __cplusplus
}
#endif
#endif /* FIX_H */
