/*
 * cpg.h - the central pattern generator network of cpgwalk: adaptive Matsuoka oscillators that
 * learn joint trajectories from a teacher and then reproduce them on their own.
 *
 * C99, fixed point only (Q4.27 unless a name says otherwise, see fix.h), no heap, no globals:
 * the caller owns one cpg_t (static or on its stack) and drives it with cpg_tick() once per
 * controller tick. Same inputs -> bit-identical outputs.
 *
 * Two layouts (cpg_config_t.layout):
 *
 *  CPG_LAYOUT_TWO_LAYER (walking). One shared adaptive rhythm generator is forced by the teacher
 *  of `rhythm_joint` (offset removed, amplitude normalised; pick a joint whose fundamental
 *  dominates, e.g. a hip); a per-joint Fourier readout on the generator's phase (cpg_pattern.h)
 *  learns every joint's shape by LMS. Progress (cpg_status_t.mode / .stage):
 *    LEARNING/ADAPT  generator adapts tau1 with coupling k0 (started at the closed form for the
 *                    teacher's period once two periods agree, if seed_from_teacher); readouts
 *                    learn. If over a window of 2 lock_cycles cycles the readout error stayed
 *                    within 1/8 but tau1 was stationary in fewer than half of them (a noisy
 *                    teacher makes the adaptation noisy), K is halved, down to k_min - the
 *                    paper's K schedule.
 *    LOCKED/SNAP     (auto, when for lock_cycles cycles tau1 is stationary - its cycle mean,
 *                    averaged over 4 cycles, moves < stationary a cycle - and
 *                    the readout error is < lock_err, or has stopped falling (< 1/8 better over
 *                    the last 2 lock_cycles cycles) while < 6 lock_err: a noisy teacher has an
 *                    error floor) tau1 frozen at that average. The entrained period is the mean
 *                    over those lock_cycles cycles (still adapting, so the teacher's period; a
 *                    measurement after the freeze would see the phase relax, ~1e-3); the natural
 *                    period at the frozen tau1 (a shadow copy of the generator running unforced,
 *                    3 cycles to settle, 2 measured) is put on it, twice (removes the adaptation
 *                    rule's bias and the Euler step's frequency shift; ~5e-5 left).
 *    LOCKED/ANNEAL   K halved every cycle, anneal_halvings times; readouts keep learning so they
 *                    absorb the small phase shift the release causes.
 *    LOCKED/RELEASED F = 0, readouts still tracking for lock_cycles cycles.
 *    LOCKED/TRIM     F = 0, readouts frozen: the phase lag of the readouts behind the teacher,
 *                    d = sum(e * dy/dphi) / sum((dy/dphi)^2), is measured over two equal halves
 *                    of H cycles each; (d2 - d1) / H is the drift per cycle, 2 pi df / f, and h
 *                    is corrected by it, once, with H >= measure_cycles / 2 and >= 256 ticks.
 *                    The snap leaves ~5e-5 (the phase runs < 0.01 rad in a half); the trim gets
 *                    to ~1e-6, which a 60 s free run at 4.5 Hz needs (270 cycles).
 *                    Then RELEASED again, the final settle: 4 / mu_n ticks (mu_n = mu / (1 + nh),
 *                    the LMS time constant) in which the readouts absorb the phase offset the
 *                    trim left, then 32 / mu_n ticks at mu_n / 4 (4x less weight noise from a
 *                    noisy teacher) during which the output blends to the readouts; then
 *                    status.teacher_needed becomes 0.
 *    FREE            (auto when auto_free, else by cpg_free_run) teacher ignored, weights fixed.
 *
 *  CPG_LAYOUT_PER_JOINT (the paper's layout, figure 2). One adaptive oscillator per joint, forced
 *  by that joint's teacher as is (F = Q(t)); the output is the oscillator's y = [ue]+ - [uf]+.
 *  Each joint on its own (cpg_get_joint_status):
 *    ADAPT   tau1 adapts with K = k0. While the teacher crosses its mean 3 or more times in one
 *            oscillator cycle (the oscillator is far below it), K doubles, up to 4 k0 (at most
 *            4): far from the teacher the rule's pull is second order in K and a weak coupling
 *            stays caught in a p:q resonance. When the cycle mean of tau1 has been stationary
 *            for lock_cycles cycles, K is halved if it stays >= k_min (the paper's schedule),
 *            else SNAP.
 *    SNAP    still adapting and entrained: over measure_cycles cycles the mean period is the
 *            teacher's and the mean tau1 is where the rule holds it. If tau1 is not stationary
 *            in one of them, ADAPT again; if the teacher did not cross once per cycle (+-1 over
 *            the window: a p:q resonance, not the teacher's frequency), K doubles and ADAPT.
 *            Else tau1 is frozen at that mean and F = 0.
 *    TRIM    free running: after 2 cycles the natural period is measured over 2 cycles and
 *            h <- h N_natural / N_teacher, twice (removes the rule's bias and the Euler step's
 *            shift; ~1e-5 left).
 *    DONE    (FREE when all joints are there and auto_free).
 *  Mode: LEARNING while any joint is in ADAPT, else LOCKED, FREE when done.

 * Teacher samples and sub-steps. cpg_tick() gets the teacher sample of the tick's instant t_k and
 * returns the outputs for the same instant t_k, then integrates the oscillators over
 * [t_k, t_k + tick] in `substeps` Euler steps. Inside the tick the forcing is the linear
 * interpolation between the previous and the current sample, i.e. the teacher delayed by one
 * tick - smooth, never extrapolated. The delay only shifts the generator's phase against the
 * teacher by a constant; the readouts are trained at the tick instants on the exact samples, so
 * their weights absorb that shift and the outputs are not delayed. (With a 20 ms tick, a 4.5 Hz
 * teacher gives 11 samples a period; they fall at drifting phases, so the LMS still sees the
 * whole cycle.) A lost sample (teach_q27 == NULL while learning, counted in status.missed) is
 * replaced in the forcing by the rhythm joint's readout once that is good, else by linear
 * extrapolation; the readouts skip it. Teacher samples are clamped to the joint limits first.
 *
 * Output continuity: while the teacher is in use the output is the (clamped) teacher; in the
 * final settle, once the trimmed readouts have re-learnt for 4 LMS time constants and match it,
 * the output blends from the teacher to the readouts over 64 ticks; at teacher-off (FREE) the readout output continues unchanged
 * (same weights, same phase), so there is no jump at the switch. (cpg_free_run() before that
 * switches to the readouts at once.)
 */
#ifndef CPG_H
#define CPG_H

#include <stdint.h>
#include "fix.h"
#include "cpg_osc.h"
#include "cpg_pattern.h"

#ifdef __cplusplus
extern "C" {
#endif

#ifndef CPG_MAX_JOINTS
#define CPG_MAX_JOINTS 22
#endif
#if CPG_MAX_JOINTS < 1 || CPG_MAX_JOINTS > 64
#error "CPG_MAX_JOINTS must be in 1..64"
#endif
#define CPG_MAX_HARMONICS CPG_PATTERN_MAX_H

/* return codes */
#define CPG_OK 0
#define CPG_E_NULL (-1)      /* a NULL pointer argument */
#define CPG_E_JOINTS (-2)    /* n_joints not in 1..CPG_MAX_JOINTS, or rhythm_joint >= n_joints */
#define CPG_E_HARMONICS (-3) /* n_harmonics > CPG_MAX_HARMONICS (two-layer needs >= 1) */
#define CPG_E_TIMING (-4)    /* tick/substeps out of range or not dividing evenly */
#define CPG_E_LIMITS (-5)    /* a joint limit with lo > hi */
#define CPG_E_PARAM (-6)     /* a gain, tau1 or schedule parameter out of range */
#define CPG_E_STATE (-7)     /* command not valid in the current mode */
#define CPG_E_BLOB (-8)      /* cpg_import: not a parameter blob (bad magic) */
#define CPG_E_LAYOUT (-9)    /* unknown layout */
/* cpg_import refusals, one reason each (cpg_strerror() says it in words; the bounds are derived
 * in cpg.c, "export / import"): */
#define CPG_E_BLOB_VERSION (-10)   /* another format version */
#define CPG_E_BLOB_CHECKSUM (-11)  /* the Fletcher-32 does not match: corrupt */
#define CPG_E_BLOB_LAYOUT (-12)    /* learned with the other layout */
#define CPG_E_BLOB_JOINTS (-13)    /* learned for another number of joints */
#define CPG_E_BLOB_HARMONICS (-14) /* learned with another number of readout harmonics */
#define CPG_E_BLOB_STEP (-15)      /* learned with another oscillator sub-step */
#define CPG_E_BLOB_UNUSED (-16)    /* reserved bytes or entries the layout does not use are not zero */
#define CPG_E_BLOB_TAU (-17)       /* an oscillator's tau1 = dt / h is outside 0.005..4 s or h > 1/2 */
#define CPG_E_BLOB_STATE (-18)     /* an oscillator state outside the bounds its arithmetic needs */
#define CPG_E_BLOB_PERIOD (-19)    /* period missing, < 2 ticks, >= 2^15 steps, or not the one of its tau1 */
#define CPG_E_BLOB_CROSSING (-20)  /* the crossing detector's state disagrees with the period/phase */
#define CPG_E_BLOB_PHASE (-21)     /* the readout phase is off the unit circle */
#define CPG_E_BLOB_PATTERN (-22)   /* readout weights beyond the bound that keeps the readout in Q range */
#define CPG_E_BLOB_RANGE (-23)     /* a readout would swing far beyond its joint's limits */

typedef enum {
    CPG_MODE_IDLE = 0,     /* not running; outputs hold */
    CPG_MODE_LEARNING = 1, /* teacher drives learning */
    CPG_MODE_LOCKED = 2,   /* entrained; snap, anneal, release, trim, settle (see above) */
    CPG_MODE_FREE = 3      /* free running: teacher ignored */
} cpg_mode_t;

typedef enum {
    CPG_STAGE_NONE = 0,
    CPG_STAGE_ADAPT = 1,    /* frequency adaptation (two-layer: K halved only for a noisy teacher) */
    CPG_STAGE_SNAP = 2,     /* measuring periods to set tau1 */
    CPG_STAGE_ANNEAL = 3,   /* halving K (two-layer) */
    CPG_STAGE_RELEASED = 4, /* F = 0, readouts (two-layer) still tracking the teacher */
    CPG_STAGE_TRIM = 5,     /* F = 0, frequency trimmed: two-layer on the frozen readouts' phase
                               error, per-joint on the natural period */
    CPG_STAGE_DONE = 6      /* teacher no longer needed */
} cpg_stage_t;

typedef enum { CPG_LAYOUT_TWO_LAYER = 0, CPG_LAYOUT_PER_JOINT = 1 } cpg_layout_t;

typedef struct {
    uint8_t layout;       /* cpg_layout_t */
    uint8_t n_joints;     /* 1..CPG_MAX_JOINTS */
    uint8_t n_harmonics;  /* two-layer readout harmonics 1..CPG_MAX_HARMONICS */
    uint8_t rhythm_joint; /* two-layer: the joint whose teacher forces the generator */
    uint8_t auto_free;    /* 1: go FREE by itself when the teacher is no longer needed */
    uint8_t anneal_halvings;   /* two-layer: K halvings before F = 0, 0..16 */
    uint8_t seed_from_teacher; /* two-layer: 1 = once two teacher periods agree, start the
                                  generator's tau1 at the closed form for that period
                                  (tau1 = 0.70431 T / 2 pi); adaptation then refines it */
    uint8_t reserved_cfg[3];
    uint16_t lock_cycles;      /* cycles a lock/stationarity condition must hold, 1..1000 */
    uint16_t measure_cycles;   /* per-joint: snap cycles; two-layer: the trim's half windows are
                                  measure_cycles / 2 cycles; 2..1000 */
    uint16_t substeps;         /* oscillator steps per tick, 1..1000 */
    uint32_t tick_us;          /* tick length, 1000..100000 us, divisible by substeps */
    int32_t tau1_q27;          /* initial tau1 in s, 0.005..4 */
    int32_t beta_q27, w_q27;   /* neuron gains, (0, 8] */
    int32_t u0_q27;            /* tonic input, (0, 8] */
    int32_t k0_q27;            /* initial coupling K, (0, 4] */
    int32_t k_min_q27;         /* per-joint: K is halved on stationary tau1 while it stays >= k_min,
                                  then snap; two-layer: lowest K of the noise schedule in ADAPT;
                                  (0, k0] */
    int32_t stationary_q27;    /* relative change of the cycle-mean tau1 that counts as
                                  stationary, (0, 0.5] */
    int32_t mu_q27;            /* two-layer readout LMS rate, (0, 1] */
    int32_t lock_err_q27;      /* two-layer: readout error (fraction of amplitude) to lock, (0, 1] */
    int32_t lim_lo_q27[CPG_MAX_JOINTS]; /* joint limits, rad; outputs are clamped to them */
    int32_t lim_hi_q27[CPG_MAX_JOINTS];
} cpg_config_t;

typedef struct {
    uint8_t mode;           /* cpg_mode_t */
    uint8_t stage;          /* cpg_stage_t (two-layer; per-joint: of joint 0) */
    uint8_t teacher_needed; /* 0 once the teacher can be switched off */
    int32_t omega_q16;      /* generator angular frequency from its measured period, rad/s
                               (Q15.16); 0 until measured */
    int32_t period_q16;     /* generator period in sub-steps (Q15.16) */
    int32_t h_q27;          /* dt / tau1 of the generator */
    int32_t tau1_q27;       /* tau1 in s */
    int32_t k_q27;          /* current coupling */
    int32_t err_q27;        /* two-layer: readout error, sum |e| / sum |q - offset| over the
                               joints (EMAs over 256 ticks), updated each generator cycle while
                               the teacher is in use (kept as it was in FREE) */
    uint32_t ticks;         /* ticks run since init */
    uint32_t cycles;        /* generator cycles since init */
    uint32_t overflow;      /* saturated fixed-point results (fix_ctx_t) */
    uint32_t missed;        /* ticks without a teacher sample while learning */
} cpg_status_t;

/* Learned parameters: plain data (1628 bytes with 22 joints), no pointers, no padding, safe to
 * store and load (bus commands); byte order is the target's (little-endian on x86-64 and
 * Cortex-M). Two-layer uses osc[0] (the generator; osc[1..n_joints-1] hold the idle oscillators'
 * states as they are) and pattern[0..n_joints-1]; per-joint uses osc[0..n_joints-1], no patterns,
 * phase 1 + 0i, since_q16 0; every entry from n_joints on is zero, and so is every readout
 * weight beyond harmonic n_harmonics. `check` is a Fletcher-32 over all bytes before it. */
#define CPG_PARAMS_MAGIC 0x31475043u /* "CPG1" little-endian */
#define CPG_PARAMS_VERSION 1u
typedef struct {
    uint32_t magic;
    uint16_t version;
    uint8_t layout, n_joints;
    uint8_t n_harmonics, reserved[3];
    uint32_t step_us;          /* sub-step the h values belong to */
    int32_t period_q16;        /* generator period, sub-steps */
    int32_t since_q16;         /* sub-steps since the generator's last crossing */
    uint32_t cross_steps;      /* the crossing detector's step count and crossing position, */
    int32_t cross_frac_q27;    /* so an imported controller measures its next period exactly */
    cpg_cplx_t phase;          /* readout phase at export */
    cpg_osc_t osc[CPG_MAX_JOINTS];
    cpg_pattern_t pattern[CPG_MAX_JOINTS];
    uint32_t check;
} cpg_params_t;

/* The whole controller state. Treat as opaque; read it through cpg_get_status(). */
typedef struct {
    cpg_config_t cfg;
    fix_ctx_t fx;
    cpg_osc_coef_t coef;
    uint8_t mode, stage;
    uint8_t teacher_needed, have_params;
    uint8_t have_sample, reserved0[3];
    uint32_t step_us;
    int32_t mu_n_q27;        /* mu / (1 + n_harmonics): normalised LMS step */
    int32_t inv_sub_q27;     /* 1 / substeps */
    int32_t h0_q27;          /* initial h */
    int32_t step_s_q27;      /* sub-step, s */
    int32_t blend_q27;       /* teacher -> readout output blend */
    /* oscillators: [0] is the two-layer generator */
    cpg_osc_t osc[CPG_MAX_JOINTS];
    cpg_osc_cross_t cross[CPG_MAX_JOINTS];
    int32_t k_q27[CPG_MAX_JOINTS];
    int32_t h_mean_prev_q27[CPG_MAX_JOINTS];
    uint16_t still[CPG_MAX_JOINTS];     /* consecutive stationary cycles */
    uint8_t jstage[CPG_MAX_JOINTS];     /* per-joint stage */
    int32_t f_prev_q27[CPG_MAX_JOINTS]; /* forcing at the previous / current sample */
    int32_t f_cur_q27[CPG_MAX_JOINTS];
    /* per-joint snap and trim */
    int64_t pj_per_sum[CPG_MAX_JOINTS];   /* periods summed in this measurement, Q15.16 steps */
    int64_t pj_h_sum[CPG_MAX_JOINTS];     /* cycle means of h summed in the snap, Q27 */
    int32_t pj_per_e_q16[CPG_MAX_JOINTS]; /* entrained (the teacher's) period, Q15.16 steps */
    uint16_t pj_n[CPG_MAX_JOINTS];        /* periods summed */
    uint16_t pj_tn[CPG_MAX_JOINTS];       /* teacher's upward crossings in the running cycle */
    uint16_t pj_tsum[CPG_MAX_JOINTS];     /* ... summed over the snap */
    uint8_t pj_tarm[CPG_MAX_JOINTS];      /* teacher below its mean by half its MAD */
    uint8_t pj_round[CPG_MAX_JOINTS];     /* trim rounds done */
    /* two-layer */
    cpg_osc_t probe;
    cpg_osc_cross_t probe_cross;
    cpg_phase_t phase;
    cpg_pattern_t pattern[CPG_MAX_JOINTS];
    int32_t mean_q27[CPG_MAX_JOINTS];   /* teacher offset (EMA) */
    int32_t mad_q27[CPG_MAX_JOINTS];    /* teacher mean absolute deviation (EMA) */
    int32_t eabs_q27[CPG_MAX_JOINTS];   /* readout mean |error| (EMA) */
    int32_t f_gain_q27;                 /* rhythm forcing normalisation */
    uint32_t n_samples;                 /* teacher samples since learn (EMA warm-up) */
    int32_t tper_q16[2];                /* last two teacher periods, ticks (Q15.16) */
    int32_t tcross_frac_q27;            /* teacher crossing position in its tick */
    uint32_t tcross_ticks;              /* ticks since the last teacher crossing */
    uint8_t tarmed, tseeded, tcrossings, reserved1;
    int32_t err_q27;
    uint16_t ok_cycles, stage_cycles;
    /* ADAPT noise schedule: windows of 2 lock_cycles cycles */
    uint16_t win_cycles, win_stat;      /* cycles in the window; stationary ones among them */
    int32_t win_err0_q27;               /* readout error at the window's start */
    uint8_t err_flat, reserved3[3];     /* the last window changed the error < 1/8 */
    int32_t h_avg_q27, h_avg_prev_q27;  /* generator: EMA of the cycle-mean h over 4 cycles */
    uint8_t snap_round, halvings_done;
    uint8_t trim_round, trimmed, trim_half, reserved2;
    uint16_t trim_cycle, trim_span;     /* cycles in this half; cycles of the first half */
    uint32_t trim_ticks, settle_ticks;  /* ticks in this half; ticks in the final settle */
    int64_t trim_num, trim_den;         /* sum e dy/dphi, sum (dy/dphi)^2 over the half (Q27) */
    int32_t trim_lag_a_q27;             /* readout lag over the first half, rad */
    int64_t meas_gen, meas_probe;       /* summed periods, Q15.16 steps */
    uint16_t meas_gen_n, meas_probe_n;
    int32_t since_cross_q16;            /* sub-steps since the generator's last crossing */
    int32_t out_q27[CPG_MAX_JOINTS];
    uint32_t ticks, cycles, missed;
} cpg_t;

/* Defaults for a layout and joint count (limits +-pi/2, tau1 0.3, beta = w = 2.5, u0 = 5,
 * 20 ms tick, 20 sub-steps of 1 ms, K0 = 0.3, ...; per-joint: the paper's K0 = 0.9 = k_min, 3 lock
 * and 4 measure cycles). Returns CPG_OK or an error code. */
int cpg_default_config(cpg_config_t *cfg, cpg_layout_t layout, unsigned n_joints);
/* Validates cfg (error code, nothing touched on error) and initialises c in CPG_MODE_IDLE. */
int cpg_init(cpg_t *c, const cpg_config_t *cfg);
/* One controller tick. teach_q27: n_joints teacher angles (rad) for this tick's instant, or NULL
 * when there is none. out_q27: n_joints joint targets for the same instant, clamped to the limits.
 * Returns the mode after the tick (>= 0) or a negative error code. */
int cpg_tick(cpg_t *c, const int32_t *teach_q27, int32_t *out_q27);
/* Commands. cpg_learn: from any mode, restart learning from scratch.
 * cpg_free_run: from LEARNING/LOCKED (teacher off now) or from IDLE after cpg_import.
 * cpg_stop: to IDLE (outputs hold), learned parameters kept. */
int cpg_learn(cpg_t *c);
int cpg_free_run(cpg_t *c);
int cpg_stop(cpg_t *c);
void cpg_get_status(const cpg_t *c, cpg_status_t *s);
/* Per-joint layout: the status figures of oscillator j (two-layer: j ignored, generator). */
int cpg_get_joint_status(const cpg_t *c, unsigned j, cpg_status_t *s);
int cpg_export(const cpg_t *c, cpg_params_t *p);
/* Checks a blob against an initialised c without touching either: the header, the checksum, the
 * configuration it was learned with (layout, joints, harmonics, sub-step) and every field against
 * the invariants the core relies on (cpg.c, "export / import"). Returns CPG_OK or the first
 * reason found (a CPG_E_BLOB* code); *index (if not NULL) is set to the oscillator or joint the
 * reason is about, or -1. */
int cpg_check_params(const cpg_t *c, const cpg_params_t *p, int *index);
/* Loads learned parameters into an initialised c after cpg_check_params(); the mode becomes
 * IDLE; cpg_free_run() then plays them. On refusal (its code) c is untouched. */
int cpg_import(cpg_t *c, const cpg_params_t *p);
/* Every CPG_OK / CPG_E_* code in words (one line, no trailing period); "unknown error code" for
 * any other value. Never NULL. */
const char *cpg_strerror(int rc);

#ifdef __cplusplus
}
#endif
#endif /* CPG_H */
