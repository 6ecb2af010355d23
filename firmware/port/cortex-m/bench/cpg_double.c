/*
 * BENCHMARK ONLY: the two-layer CPG tick in double precision (see cpg_double.h). Each function
 * names the fixed-point function of firmware/core it mirrors.
 */
#include "cpg_double.h"

#include <math.h>
#include <stddef.h>

#define PI_D 3.14159265358979323846
#define TWO_PI_D (2.0 * PI_D)
#define H_MIN (1.0 / 131072.0) /* cpg_osc.c: 2^10 in Q27 */
#define H_MAX 0.5
#define EMA_SHIFT 8u
#define BLEND_STEP (1.0 / 64.0)
#define F_LIMIT 4.0
#define SEED_CONST 8.92112

static double pos(double x) { return x > 0.0 ? x : 0.0; }
static double clampd(double x, double lo, double hi) { return x < lo ? lo : (x > hi ? hi : x); }

/* cpg_osc_init / cpg_osc_output */
static void osc_init(cpgd_osc_t *o, double h)
{
    o->ue = 0.125;
    o->uf = o->ve = o->vf = 0.0;
    o->h = clampd(h, H_MIN, H_MAX);
}

static double osc_output(const cpgd_osc_t *o) { return pos(o->ue) - pos(o->uf); }

/* cpg_osc_step */
static double osc_step(cpgd_osc_t *o, const cpgd_t *c, double kf, int adapt)
{
    const double pe = pos(o->ue), pf = pos(o->uf), h = o->h;
    const double due = c->u0 - o->ue - c->beta * o->ve - c->w * pf + 0.5 * kf;
    const double duf = c->u0 - o->uf - c->beta * o->vf - c->w * pe - 0.5 * kf;
    const double dve = pe - o->ve, dvf = pf - o->vf;
    if (adapt && kf != 0.0) {
        const double d = o->ve - o->vf, y = pe - pf;
        const double r = d * d + y * y;
        const double s = r > 0.0 ? d / sqrt(r) : 0.0; /* fix_unit_ratio */
        o->h = clampd(h - h * h * (kf * s), H_MIN, H_MAX);
    }
    o->ue += h * due;
    o->uf += h * duf;
    o->ve += 0.5 * h * dve;
    o->vf += 0.5 * h * dvf;
    return osc_output(o);
}

/* cpg_osc_cross_init / cpg_osc_cross_update */
static void cross_init(cpgd_cross_t *x, double y)
{
    x->y_prev = y;
    x->frac = 1.0;
    x->steps = 0u;
    x->h_sum = 0.0;
    x->period = 0.0;
    x->h_mean = 0.0;
    x->crossings = 0u;
}

static int cross_update(cpgd_cross_t *x, double y, double h)
{
    int hit = 0;
    x->steps++;
    x->h_sum += h;
    if (x->y_prev < 0.0 && y >= 0.0) {
        const double f = -x->y_prev / (y - x->y_prev);
        if (x->crossings > 0u) {
            x->period = (double)x->steps + (f - x->frac);
            x->h_mean = x->h_sum / (double)x->steps;
        }
        x->crossings++;
        x->frac = f;
        x->steps = 0u;
        x->h_sum = 0.0;
        hit = 1;
    }
    x->y_prev = y;
    return hit;
}

/* cpg_cplx_mul / cpg_cplx_renorm / cpg_cplx_expi (argument halving, Taylor, squaring: the same
 * algorithm, so no libm trigonometry) */
static cpgd_cplx_t cmul(cpgd_cplx_t a, cpgd_cplx_t b)
{
    cpgd_cplx_t r;
    r.re = a.re * b.re - a.im * b.im;
    r.im = a.re * b.im + a.im * b.re;
    return r;
}

static cpgd_cplx_t renorm(cpgd_cplx_t z)
{
    const double g = 0.5 * (3.0 - (z.re * z.re + z.im * z.im));
    cpgd_cplx_t r;
    r.re = z.re * g;
    r.im = z.im * g;
    return r;
}

static double wrap(double a)
{
    while (a > PI_D) {
        a -= TWO_PI_D;
    }
    while (a <= -PI_D) {
        a += TWO_PI_D;
    }
    return a;
}

static cpgd_cplx_t expi(double a0)
{
    const double w = wrap(a0);
    double a = w, scale = 1.0;
    unsigned k = 0u;
    while (a > 0.5 || a < -0.5) {
        k++;
        scale *= 0.5;
        a = w * scale;
    }
    /* Taylor to a^10 / a^11 (fix_cos_sin_small), Horner in a^2 */
    static const double inv_fact[12] = {1.0, 1.0, 1.0 / 2, 1.0 / 6, 1.0 / 24, 1.0 / 120, 1.0 / 720, 1.0 / 5040,
                                        1.0 / 40320, 1.0 / 362880, 1.0 / 3628800, 1.0 / 39916800};
    const double a2 = a * a;
    double pc = inv_fact[10], ps = inv_fact[11];
    for (int i = 8; i >= 0; i -= 2) {
        pc = inv_fact[i] - a2 * pc;
    }
    for (int i = 9; i >= 1; i -= 2) {
        ps = inv_fact[i] - a2 * ps;
    }
    cpgd_cplx_t z;
    z.re = pc;
    z.im = a * ps;
    while (k > 0u) {
        z = renorm(cmul(z, z));
        k--;
    }
    return z;
}

/* cpg_phase_set_period / cpg_phase_sync / cpg_phase_advance */
static void phase_set_period(cpgd_t *c, double period)
{
    if (period <= 1.0) {
        return;
    }
    c->phase_period = period;
    c->dphi = TWO_PI_D / period;
    c->rot = expi(wrap(c->dphi * (double)c->S));
}

static void phase_sync(cpgd_t *c, double since) { c->z = expi(wrap(c->dphi * since)); }

static void phase_advance(cpgd_t *c) { c->z = renorm(cmul(c->z, c->rot)); }

/* cpg_default_config + cpg_init + reset_learning, two-layer */
static void reset_learning(cpgd_t *c)
{
    osc_init(&c->osc, c->h0);
    cross_init(&c->cross, osc_output(&c->osc));
    c->k = c->k0;
    for (unsigned j = 0; j < CPG_MAX_JOINTS; j++) {
        for (unsigned i = 0; i < 1u + 2u * CPG_MAX_HARMONICS; i++) {
            c->w_[j][i] = 0.0;
        }
        c->mean[j] = c->mad[j] = c->eabs[j] = 0.0;
    }
    c->z.re = 1.0;
    c->z.im = 0.0;
    c->rot = c->z;
    c->dphi = 0.0;
    c->phase_period = 0.0;
    c->since = 0.0;
    c->f_prev = c->f_cur = 0.0;
    c->f_gain = 1.0;
    c->err = 1.0;
    c->h_mean_prev = 0.0;
    c->have_sample = 0u;
    c->n_samples = 0u;
    c->tseeded = c->tarmed = c->tcrossings = 0u;
    c->tcross_ticks = 0u;
    c->tcross_frac = 0.0;
    c->tper[0] = c->tper[1] = 0.0;
}

int cpgd_init(cpgd_t *c, unsigned n_joints, const double *lim_lo, const double *lim_hi)
{
    if (c == NULL || n_joints < 1u || n_joints > CPG_MAX_JOINTS) {
        return -1;
    }
    c->n = n_joints;
    c->nh = 4u;
    c->S = 20u;
    c->rhythm = 0u;
    c->beta = 2.5;
    c->w = 2.5;
    c->u0 = 5.0;
    c->k0 = 0.3;
    c->mu_n = 0.2 / (1.0 + (double)c->nh);
    c->step_s = 0.001;
    c->h0 = c->step_s / 0.3;
    c->inv_sub = 1.0 / (double)c->S;
    for (unsigned j = 0; j < n_joints; j++) {
        c->lim_lo[j] = lim_lo[j];
        c->lim_hi[j] = lim_hi[j];
    }
    reset_learning(c);
    c->mode = (uint8_t)CPG_MODE_IDLE;
    c->stage = (uint8_t)CPG_STAGE_NONE;
    c->ticks = c->cycles = 0u;
    return 0;
}

void cpgd_learn(cpgd_t *c)
{
    reset_learning(c);
    c->mode = (uint8_t)CPG_MODE_LEARNING;
    c->stage = (uint8_t)CPG_STAGE_ADAPT;
}

void cpgd_free_run(cpgd_t *c)
{
    c->mode = (uint8_t)CPG_MODE_FREE;
}

/* teacher_stats (EMA whose length grows to 2^EMA_SHIFT samples, ema_shift) */
static void teacher_stats(cpgd_t *c, unsigned j, double q)
{
    unsigned sh = 0u;
    while (sh < EMA_SHIFT && ((uint32_t)2 << sh) <= c->n_samples) {
        sh++;
    }
    const double a = 1.0 / (double)((uint32_t)1 << sh);
    if (!c->have_sample) {
        c->mean[j] = q;
        c->mad[j] = 0.0;
        c->w_[j][0] = q;
        return;
    }
    c->mean[j] += (q - c->mean[j]) * a;
    c->mad[j] += (fabs(q - c->mean[j]) - c->mad[j]) * a;
}

/* teacher_period: seed tau1 from the teacher's own period once two periods agree */
static void teacher_period(cpgd_t *c)
{
    const double f0 = c->f_prev, f1 = c->f_cur;
    c->tcross_ticks++;
    if (f1 < -0.5) {
        c->tarmed = 1u;
    }
    if (c->tarmed && f0 < 0.0 && f1 >= 0.0) {
        const double fr = -f0 / (f1 - f0);
        if (c->tcrossings > 0u) {
            c->tper[0] = c->tper[1];
            c->tper[1] = (double)c->tcross_ticks + (fr - c->tcross_frac);
            if (c->tper[0] > 0.0 && fabs(c->tper[1] - c->tper[0]) <= c->tper[1] / 16.0) {
                c->osc.h = clampd(SEED_CONST / (c->tper[1] * (double)c->S), H_MIN, H_MAX);
                c->tseeded = 1u;
            }
        }
        if (c->tcrossings < 255u) {
            c->tcrossings++;
        }
        c->tcross_frac = fr;
        c->tcross_ticks = 0u;
        c->tarmed = 0u;
    }
}

/* two_layer_cycle, ADAPT stage only: the error figure and the cycle mean of h */
static void cycle(cpgd_t *c)
{
    double se = 0.0, sa = 0.0;
    for (unsigned j = 0; j < c->n; j++) {
        se += c->eabs[j];
        sa += c->mad[j];
    }
    c->err = sa > 0.0 ? se / sa : 1.0;
    c->h_mean_prev = c->cross.h_mean;
}

/* tick_two_layer */
int cpgd_tick(cpgd_t *c, const double *teach, double *out)
{
    const unsigned n = c->n, nh = c->nh, S = c->S, r = c->rhythm;
    const int learning = c->mode == (uint8_t)CPG_MODE_LEARNING;
    const int have = learning && teach != NULL;
    cpgd_cplx_t zk[CPG_MAX_HARMONICS];
    unsigned cross_s = 0u;
    double cross_f = 0.0;
    int crossed = 0;

    c->ticks++;
    if (c->mode == (uint8_t)CPG_MODE_IDLE) {
        return (int)c->mode;
    }
    /* 1. readout at this tick's instant, LMS on the teacher sample (cpg_pattern_basis/eval/learn) */
    zk[0] = c->z;
    for (unsigned k = 1; k < nh; k++) {
        zk[k] = cmul(zk[k - 1u], c->z);
    }
    for (unsigned j = 0; j < n; j++) {
        double *w = c->w_[j];
        if (have) {
            teacher_stats(c, j, teach[j]);
        }
        double y = w[0];
        for (unsigned k = 0; k < nh; k++) {
            y += w[2u * k + 1u] * zk[k].re + w[2u * k + 2u] * zk[k].im;
        }
        if (have) {
            const double e = teach[j] - y;
            c->eabs[j] += (fabs(e) - c->eabs[j]) / 256.0;
            if (c->have_sample) {
                const double g = c->mu_n * e;
                w[0] += g;
                for (unsigned k = 0; k < nh; k++) {
                    w[2u * k + 1u] += g * zk[k].re;
                    w[2u * k + 2u] += g * zk[k].im;
                }
            }
        }
        /* 2. output for the same instant */
        out[j] = clampd(have ? teach[j] : y, c->lim_lo[j], c->lim_hi[j]);
    }
    /* 3. forcing: rhythm joint, offset removed, amplitude normalised */
    c->f_prev = c->f_cur;
    if (have) {
        const double amp = c->mad[r] * (0.5 * PI_D);
        c->f_gain = amp > 1.0 / 16.0 ? 1.0 / amp : 0.0;
        c->f_cur = clampd((teach[r] - c->mean[r]) * c->f_gain, -F_LIMIT, F_LIMIT);
        if (!c->have_sample) {
            c->f_prev = c->f_cur;
        }
        c->have_sample = 1u;
        c->n_samples++;
        if (!c->tseeded) {
            teacher_period(c);
        }
    } else {
        c->f_cur = 0.0;
    }
    /* 4. oscillator sub-steps (forcing_at: linear interpolation between the samples) */
    for (unsigned s = 1; s <= S; s++) {
        const double k = learning ? c->k : 0.0;
        const double kf = k != 0.0 ? k * (c->f_prev + (c->f_cur - c->f_prev) * ((double)s * c->inv_sub)) : 0.0;
        const double h = c->osc.h;
        const double y = osc_step(&c->osc, c, kf, learning);
        if (cross_update(&c->cross, y, h)) {
            crossed = 1;
            cross_s = s;
            cross_f = c->cross.frac;
            c->cycles++;
            if (c->cross.period > 0.0) {
                phase_set_period(c, c->cross.period);
            }
            if (learning) {
                cycle(c);
            }
        }
    }
    /* 5. readout phase at the end of the tick */
    if (crossed && c->phase_period > 0.0) {
        c->since = (double)(S - cross_s) + (1.0 - cross_f);
        phase_sync(c, c->since);
    } else {
        c->since += (double)S;
        phase_advance(c);
    }
    return (int)c->mode;
}
