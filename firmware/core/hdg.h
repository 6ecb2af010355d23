/*
 * hdg.h - the heading reflex: the IMU yaw rate integrated into a heading, and a PI law that turns
 * one foot out on the hip yaw-pitch joints (rlj1 / llj1) to steer the walk back. The reference
 * model, in double precision, is teachers/heading.py (HeadingReflex); this is its fixed-point
 * implementation, checked against it by tests/firmware/test_hdg.py.
 *
 * Per tick (in this order, as the model):
 *   if the gyro sample is fresh:
 *       psi  <- clip(psi + gyro_z dt, +-HDG_PSI_MAX)           heading since reset, rad (CCW +)
 *       lat  <- clip(lat + psi dt, +-HDG_LAT_MAX)              its integral, rad s: the lateral
 *                                                              offset over the speed (y ~ v lat)
 *       e     = clip(psi + gain_y lat, +-HDG_PSI_MAX)          the heading error against the
 *                                                              set-point -gain_y lat (holds the line)
 *       ipsi <- clip(ipsi + e dt, +-u_max / gain_i)            its integral, rad s (anti-windup)
 *   u = clip(gain e + gain_i ipsi, +-u_max)                    rad
 *   offsets (hdg_offsets): rlj1 += -max(u, 0), llj1 += -max(-u, 0)   (each foot only turns out)
 * A stale sample (lost frame) is not integrated; u is then recomputed from the held state.
 * gain_y = 0 is the plain PI reflex on the heading, bit for bit (e = psi exactly): the PI holds
 * the heading's mean at 0 but ends with ipsi = lat = u_bias / gain_i, i.e. a lateral offset
 * v u_bias / gain_i for a walk that needs a steady toe-out u_bias to go straight. With gain_y > 0
 * the integrator ends at e = 0 on average and the loop drives lat to 0: lateral dynamics
 * dy/dt = v psi = -gain_y y (time constant 1 / gain_y), the heading loop's settled.
 *
 * Representation (why): no division and no float in hdg_tick, and no drift from rounding.
 *   psi_nrad  int64, 1e-9 rad. The gyro arrives in 1e-3 rad/s (bus units) and the tick is a whole
 *             number of microseconds, so gyro_e3 * tick_us is the exact increment in 1e-9 rad:
 *             the heading is integrated without any rounding at all, and its clamp (+-8e9) is
 *             exact. (|psi_nrad| <= 8e9 + 3.3e9 < 2^34.)
 *   ui_q48    int64, Q15.48 rad: the integral term gain_i * ipsi itself, clamped to +-u_max. This
 *             is the model's clip(ipsi, +-u_max/gain_i) multiplied through by gain_i (identical in
 *             exact arithmetic, also for gain_i = 0, where both stay 0), and it keeps the state
 *             bounded by u_max whatever gain_i is (u_max / gain_i can be 2^23 rad s).
 *   lat_fs    int64, 1e-15 rad s: lat += psi_nrad * tick_us, exact again (|lat_fs| <= 8e15 + 8e14).
 *   e_nrad    int64, 1e-9 rad: psi_nrad + round(round(lat_fs 2^-20) * ky_m 2^-ky_sh), clamped
 *             like psi (the 2^-20 pre-shift keeps the product below 2^62 with |lat| <= 8 rad s).
 *   gain * e / 1e9 and gain_i * dt / 1e9 are per-nrad coefficients m * 2^-sh with a 29-bit
 *             mantissa m, computed once by hdg_init (a bit-serial integer division: no 64-bit
 *             division call on a Cortex-M0). Per tick: two int64 products psi_nrad * m (< 2^62),
 *             rounded shifts, compares.
 * Error against the double model with the same (quantised) parameters, per tick:
 *   |u_fix - u| <= 2^-27 (two roundings of half a Q4.27 LSB) + 2^-29 (|gain psi| + sum over the
 *   integrated ticks of |gain_i psi dt|) (the mantissas' relative rounding) + ticks * 2^-49
 *   (the integrator's rounding in Q48); clipping never increases an error (it is 1-Lipschitz).
 *   With gain_y > 0, e carries an error |de| <= 0.5e-9 (its rounding) + gain_y 2^19 1e-15 (the
 *   pre-shift) + 2^-29 |gain_y lat| (the mantissa) rad, which reaches u as gain |de| + the sum over
 *   the integrated ticks of gain_i |de| dt.
 *   Measured over 60 s of a random +-3 rad/s trace: see tests/firmware/test_hdg.py (~1e-8 rad).
 *
 * Q formats: _q24 is Q7.24 (gains, range +-128, LSB 6e-8), _q27 Q4.27 (fix.h), _q48 Q15.48,
 * _nrad 1e-9 rad, _e3 1e-3 rad/s (the IMU_GYRO bus unit). No heap, no globals; the caller owns
 * the hdg_t.
 */
#ifndef HDG_H
#define HDG_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* return codes */
#define HDG_OK 0
#define HDG_E_NULL (-1)   /* a NULL pointer argument */
#define HDG_E_PARAM (-2)  /* gain / gain_i / gain_y not in 0..64, or u_max not in 0..0.5 rad */
#define HDG_E_TIMING (-3) /* tick_us not in HDG_TICK_US_MIN..HDG_TICK_US_MAX */

/* limits (teachers/heading.py: GAIN_LIMIT, U_MAX_LIMIT, PSI_MAX_RAD) */
#define HDG_GAIN_MAX_Q24 ((int32_t)64 << 24)       /* 64 */
#define HDG_U_MAX_MAX_Q27 ((int32_t)1 << 26)       /* 0.5 rad: lj1's range is -90..+1 deg */
#define HDG_PSI_MAX_NRAD ((int64_t)8000000000LL)   /* 8 rad: more than a turn; u is saturated */
#define HDG_LAT_MAX_FS ((int64_t)8000000000000000LL) /* 8 rad s (8 m off the line at 1 m/s) */
#define HDG_TICK_US_MIN 1000u
#define HDG_TICK_US_MAX 100000u

typedef struct {
    int32_t gain_q24;   /* rad of toe-out per rad of heading, 0..64 (Q7.24) */
    int32_t gain_i_q24; /* rad of toe-out per rad s of integrated heading, 0..64 (Q7.24) */
    int32_t u_max_q27;  /* the largest toe-out, 0..0.5 rad (Q4.27) */
    uint32_t tick_us;   /* the controller tick dt, HDG_TICK_US_MIN..HDG_TICK_US_MAX */
    int32_t gain_y_q24; /* 1/s: the heading set-point is -gain_y * lat (lat = integral of psi dt,
                           rad s ~ lateral offset / speed); 0..64 (Q7.24), 0 = the PI on psi alone */
} hdg_config_t;

typedef struct {
    int32_t psi_q27;   /* heading since reset, rad (Q4.27) */
    int32_t ui_q27;    /* integral term gain_i * ipsi, rad (Q4.27) */
    int32_t lat_q24;   /* lat, the integral of the heading, rad s (Q7.24) */
    int32_t e_q27;     /* the heading error psi + gain_y lat, rad (Q4.27) */
    int32_t u_q27;     /* the last output, rad (Q4.27) */
    uint32_t ticks;    /* hdg_tick calls since reset */
    uint32_t stale;    /* of them with a stale sample (not integrated) */
    uint32_t sat_psi;  /* ticks the heading or heading-error clamp (+-8 rad) engaged */
    uint32_t sat_lat;  /* ticks the lat clamp (+-8 rad s) engaged */
    uint32_t sat_int;  /* ticks the anti-windup clamp engaged */
    uint32_t sat_u;    /* ticks the output clamp (+-u_max) engaged */
} hdg_status_t;

/* The whole reflex: configuration, coefficients derived from it, state, counters. Treat as
 * opaque; read it through hdg_get_status(). */
typedef struct {
    hdg_config_t cfg;
    /* derived by hdg_init: gain * psi in Q4.27 = (psi_nrad * kp_m) >> kp_sh,
       gain_i * psi * dt in Q15.48 = (psi_nrad * ki_m) >> ki_sh,
       gain_y * lat in nrad = (round(lat_fs 2^-20) * ky_m) >> ky_sh; m = 0 for a zero gain */
    int32_t kp_m, ki_m, ky_m;
    uint8_t kp_sh, ki_sh, ky_sh, reserved;
    int64_t ui_max_q48; /* u_max in Q15.48 */
    /* state */
    int64_t psi_nrad;
    int64_t lat_fs;  /* 1e-15 rad s */
    int64_t e_nrad;  /* the last heading error (held over a stale sample) */
    int64_t ui_q48;
    int32_t u_q27;
    /* counters (saturating) */
    uint32_t ticks, stale, sat_psi, sat_lat, sat_int, sat_u;
} hdg_t;

/* Validates cfg (HDG_E_PARAM, HDG_E_TIMING; h is left untouched then), derives the
 * coefficients, resets the state. */
int hdg_init(hdg_t *h, const hdg_config_t *cfg);
/* Heading, integral, output and counters to 0 (the start of a walk). */
void hdg_reset(hdg_t *h);
/* 1 when the configuration can give a nonzero output (gain or gain_i > 0, and u_max > 0; gain_y
 * alone acts through them). */
int hdg_active(const hdg_config_t *cfg);
/* One tick: integrates gyro_z_e3 (yaw rate, 1e-3 rad/s, the IMU_GYRO z signal) when fresh != 0,
 * then writes u (rad, Q4.27, within +-u_max) to *u_q27. Returns HDG_OK or HDG_E_NULL. */
int hdg_tick(hdg_t *h, int16_t gyro_z_e3, int fresh, int32_t *u_q27);
/* The joint offsets of an output u (rad, Q4.27, both <= 0): *rlj1 = -max(u, 0),
 * *llj1 = -max(-u, 0). Turned left (u > 0): the right toes turn out, which turns the robot back. */
void hdg_offsets(int32_t u_q27, int32_t *rlj1_q27, int32_t *llj1_q27);
void hdg_get_status(const hdg_t *h, hdg_status_t *st);

#ifdef __cplusplus
}
#endif
#endif /* HDG_H */
