/* cpg_params.c - the learned-parameter blob (cpg_params_t, cpg.h): export, the import checks with
 * the bounds they come from, import. */
#include "cpg.h"
#include "cpg_internal.h"

#include <stddef.h>
#include <string.h>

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
    const int64_t ref = (int64_t)CPG_SEED_CONST_Q27 << 16 /* 2 pi / 0.70431 */;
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
    cpg_reset_learning(c);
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
