/* hdg.c - the heading reflex in fixed point (see hdg.h; reference: teachers/heading.py). */
#include "hdg.h"

#include <string.h>

#include "fix.h"

/* mantissas of the per-nrad coefficients: [2^28, 2^29), so psi_nrad * m < 8e9 * 2^29 < 2^62
 * (fix_rshift_round64's precondition) */
#define HDG_M_BITS 29

static uint32_t sat_inc(uint32_t v) { return v == UINT32_MAX ? v : v + 1u; }

/* n / d = m * 2^-sh, m in [2^(HDG_M_BITS-1), 2^HDG_M_BITS) rounded to nearest, for 0 < n < 2^61,
 * 0 < d < 2^61. Restoring division one bit at a time - shifts, compares, subtractions - so init
 * needs no division instruction or 64-bit division helper (__aeabi_uldivmod) either. */
static int32_t norm_ratio(uint64_t n, uint64_t d, int *sh)
{
    uint64_t r = n;
    uint32_t q = 0u;
    int e = 0, i;
    while (r >= (d << 1)) { /* d <= r < 2^61 here, so d << 1 < 2^62 */
        d <<= 1;
        e--;
    }
    while (r < d) { /* r < d < 2^62 */
        r <<= 1;
        e++;
    }
    /* now d <= r < 2 d and n / d_in = (r / d) * 2^-e */
    for (i = 0; i < HDG_M_BITS; i++) {
        q <<= 1;
        if (r >= d) {
            q |= 1u;
            r -= d;
        }
        r <<= 1; /* r < d before: r < 2 d < 2^63 */
    }
    if (r >= d) /* the next quotient bit: round half up */
        q++;
    e += HDG_M_BITS - 1;
    if (q == (uint32_t)1 << HDG_M_BITS) {
        q >>= 1;
        e--;
    }
    *sh = e;
    return (int32_t)q;
}

int hdg_active(const hdg_config_t *cfg)
{
    return cfg != 0 && (cfg->gain_q24 > 0 || cfg->gain_i_q24 > 0) && cfg->u_max_q27 > 0;
}

int hdg_init(hdg_t *h, const hdg_config_t *cfg)
{
    int kp_sh = 0, ki_sh = 0, ky_sh = 0;
    int32_t kp_m = 0, ki_m = 0, ky_m = 0;
    if (h == 0 || cfg == 0)
        return HDG_E_NULL;
    if (cfg->gain_q24 < 0 || cfg->gain_q24 > HDG_GAIN_MAX_Q24 || cfg->gain_i_q24 < 0 ||
        cfg->gain_i_q24 > HDG_GAIN_MAX_Q24 || cfg->gain_y_q24 < 0 || cfg->gain_y_q24 > HDG_GAIN_MAX_Q24 ||
        cfg->u_max_q27 < 0 || cfg->u_max_q27 > HDG_U_MAX_MAX_Q27)
        return HDG_E_PARAM;
    if (cfg->tick_us < HDG_TICK_US_MIN || cfg->tick_us > HDG_TICK_US_MAX)
        return HDG_E_TIMING;
    /* gain psi in Q4.27 = gain_q24 2^-24 * psi_nrad 1e-9 * 2^27 = psi_nrad * gain_q24 / 1.25e8 */
    if (cfg->gain_q24 > 0)
        kp_m = norm_ratio((uint64_t)cfg->gain_q24, 125000000u, &kp_sh);
    /* gain_i psi dt in Q15.48 = gain_i_q24 2^-24 * psi_nrad 1e-9 * tick_us 1e-6 * 2^48
     *                        = psi_nrad * (gain_i_q24 tick_us / 1e15) * 2^24 */
    if (cfg->gain_i_q24 > 0) {
        ki_m = norm_ratio((uint64_t)cfg->gain_i_q24 * cfg->tick_us, 1000000000000000ull, &ki_sh);
        ki_sh -= 24;
    }
    /* gain_y lat in nrad = gain_y_q24 2^-24 * lat_fs 1e-15 * 1e9 = (lat_fs 2^-20) * gain_y_q24 / 1.6e7 */
    if (cfg->gain_y_q24 > 0)
        ky_m = norm_ratio((uint64_t)cfg->gain_y_q24, 16000000u, &ky_sh);
    /* with the ranges above: kp_sh 25..55, ki_sh 8..44, ky_sh 22..52, all within
       fix_rshift_round64's 1..62 */
    memset(h, 0, sizeof *h);
    h->cfg = *cfg;
    h->kp_m = kp_m;
    h->ki_m = ki_m;
    h->ky_m = ky_m;
    h->kp_sh = (uint8_t)kp_sh;
    h->ki_sh = (uint8_t)ki_sh;
    h->ky_sh = (uint8_t)ky_sh;
    h->ui_max_q48 = (int64_t)cfg->u_max_q27 * ((int64_t)1 << 21);
    return HDG_OK;
}

void hdg_reset(hdg_t *h)
{
    if (h == 0)
        return;
    h->psi_nrad = 0;
    h->lat_fs = 0;
    h->e_nrad = 0;
    h->ui_q48 = 0;
    h->u_q27 = 0;
    h->ticks = h->stale = h->sat_psi = h->sat_lat = h->sat_int = h->sat_u = 0u;
}

int hdg_tick(hdg_t *h, int16_t gyro_z_e3, int fresh, int32_t *u_q27)
{
    int64_t u;
    if (h == 0 || u_q27 == 0)
        return HDG_E_NULL;
    h->ticks = sat_inc(h->ticks);
    if (fresh) {
        /* exact: 1e-3 rad/s * 1 us = 1e-9 rad */
        int64_t psi = h->psi_nrad + (int64_t)gyro_z_e3 * (int64_t)h->cfg.tick_us;
        if (psi > HDG_PSI_MAX_NRAD || psi < -HDG_PSI_MAX_NRAD) {
            psi = psi > 0 ? HDG_PSI_MAX_NRAD : -HDG_PSI_MAX_NRAD;
            h->sat_psi = sat_inc(h->sat_psi);
        }
        h->psi_nrad = psi;
        /* the model integrates the heading after this tick's update (psi <- ..., then lat <- ...);
           exact: 1e-9 rad * 1 us = 1e-15 rad s, |psi * tick_us| <= 8e14 */
        {
            int64_t lat = h->lat_fs + psi * (int64_t)h->cfg.tick_us;
            if (lat > HDG_LAT_MAX_FS || lat < -HDG_LAT_MAX_FS) {
                lat = lat > 0 ? HDG_LAT_MAX_FS : -HDG_LAT_MAX_FS;
                h->sat_lat = sat_inc(h->sat_lat);
            }
            h->lat_fs = lat;
        }
        /* e = psi exactly when gain_y = 0 (the PI on the heading, unchanged) */
        if (h->ky_m != 0) {
            /* |round(lat 2^-20)| <= 7.7e9 < 2^33, ky_m < 2^29: the product < 2^62 */
            psi += fix_rshift_round64(fix_rshift_round64(h->lat_fs, 20) * h->ky_m, h->ky_sh);
            if (psi > HDG_PSI_MAX_NRAD || psi < -HDG_PSI_MAX_NRAD) {
                psi = psi > 0 ? HDG_PSI_MAX_NRAD : -HDG_PSI_MAX_NRAD;
                h->sat_psi = sat_inc(h->sat_psi);
            }
        }
        h->e_nrad = psi;
        if (h->ki_m != 0) {
            int64_t ui = h->ui_q48 + fix_rshift_round64(psi * h->ki_m, h->ki_sh);
            if (ui > h->ui_max_q48 || ui < -h->ui_max_q48) {
                ui = ui > 0 ? h->ui_max_q48 : -h->ui_max_q48;
                h->sat_int = sat_inc(h->sat_int);
            }
            h->ui_q48 = ui;
        }
    } else {
        h->stale = sat_inc(h->stale);
    }
    /* |gain psi| <= 512 rad and |ui| <= 0.5 rad: the sum cannot overflow int64 */
    u = fix_rshift_round64(h->ui_q48, 21);
    if (h->kp_m != 0)
        u += fix_rshift_round64(h->e_nrad * h->kp_m, h->kp_sh);
    if (u > h->cfg.u_max_q27 || u < -(int64_t)h->cfg.u_max_q27) {
        u = u > 0 ? h->cfg.u_max_q27 : -h->cfg.u_max_q27;
        h->sat_u = sat_inc(h->sat_u);
    }
    h->u_q27 = (int32_t)u;
    *u_q27 = h->u_q27;
    return HDG_OK;
}

void hdg_offsets(int32_t u_q27, int32_t *rlj1_q27, int32_t *llj1_q27)
{
    if (rlj1_q27 != 0)
        *rlj1_q27 = u_q27 > 0 ? -u_q27 : 0; /* -max(u, 0) */
    if (llj1_q27 != 0)
        *llj1_q27 = u_q27 < 0 ? u_q27 : 0;  /* -max(-u, 0) */
}

void hdg_get_status(const hdg_t *h, hdg_status_t *st)
{
    if (h == 0 || st == 0)
        return;
    memset(st, 0, sizeof *st);
    /* psi in Q4.27 = psi_nrad * 2^27 / 1e9 = psi_nrad * 2^18 / 5^9 (diagnostics only: not in the
     * control path); 2^50 / 5^9 = 576460752.3 in Q32, |psi_nrad| * that < 2^63 */
    st->psi_q27 = (int32_t)fix_rshift_round64(h->psi_nrad * 576460752LL, 32);
    st->ui_q27 = (int32_t)fix_rshift_round64(h->ui_q48, 21);
    st->e_q27 = (int32_t)fix_rshift_round64(h->e_nrad * 576460752LL, 32);
    /* lat in Q7.24 = lat_fs * 2^24 / 1e15 = (lat_fs 2^-20) * 2^44 / 1e15; 2^76 / 1e15 = 75557863.7 in
       Q32 (|lat_fs 2^-20| < 2^33, the product < 2^60) */
    st->lat_q24 = (int32_t)fix_rshift_round64(fix_rshift_round64(h->lat_fs, 20) * 75557864LL, 32);
    st->u_q27 = h->u_q27;
    st->ticks = h->ticks;
    st->stale = h->stale;
    st->sat_psi = h->sat_psi;
    st->sat_lat = h->sat_lat;
    st->sat_int = h->sat_int;
    st->sat_u = h->sat_u;
}
