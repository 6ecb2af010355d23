/*
 * hdg_runner.c - benchmark image of the heading reflex (core/hdg.h): HDG_BENCH_TICKS calls of
 * hdg_tick() on a pseudo-random yaw rate (+-4 rad/s, every 16th sample stale), each between the
 * measurement markers (cm_marker.h), after HDG_BENCH_CALIB empty marker pairs (their fixed cost).
 * The console gets "hdg: ticks=N u_sum=S psi_q27=P u_q27=U": S is the wrapping sum of the outputs,
 * which tests/bench/bench_cross.py checks against the same sequence run on the host, so the
 * figure is of a tick that computed the right thing. The gyro sequence (a 32-bit LCG, Numerical
 * Recipes' constants) and the configuration are repeated there.
 */
#include <stdint.h>

#include "cm_marker.h"
#include "hdg.h"
#include "semihost.h"

#define HDG_BENCH_TICKS 3000u
#define HDG_BENCH_CALIB 8u

static hdg_t hdg; /* static, as the application holds it */

static void put_kv(char **p, const char *key, int64_t v)
{
    char digits[24];
    unsigned n = 0u;
    uint64_t m = v < 0 ? (uint64_t)0 - (uint64_t)v : (uint64_t)v;
    while (*key != '\0')
        *(*p)++ = *key++;
    if (v < 0)
        *(*p)++ = '-';
    do {
        digits[n++] = (char)('0' + (int)(m % 10u));
        m /= 10u;
    } while (m != 0u);
    while (n > 0u)
        *(*p)++ = digits[--n];
}

int main(void)
{
    hdg_config_t cfg;
    hdg_status_t st;
    char line[160], *p = line;
    uint32_t x = 12345u, u_sum = 0u, t;
    int32_t u = 0;
    unsigned i;

    cfg.gain_q24 = 1 << 23;     /* 0.5 */
    cfg.gain_i_q24 = 1 << 23;   /* 0.5 */
    cfg.u_max_q27 = 13421773;   /* 0.1 rad */
    cfg.tick_us = 20000u;
    cfg.gain_y_q24 = 0;         /* the PI on the heading (the golden figures) */
    if (hdg_init(&hdg, &cfg) != HDG_OK) {
        cm_sh_write0("hdg: init refused\n");
        return 1;
    }
    for (i = 0u; i < HDG_BENCH_CALIB; i++) {
        cm_mark_begin();
        cm_mark_end();
    }
    for (t = 0u; t < HDG_BENCH_TICKS; t++) {
        int16_t gyro;
        x = x * 1664525u + 1013904223u;
        gyro = (int16_t)((int32_t)((x >> 16) & 0x1FFFu) - 4096);
        cm_mark_begin();
        (void)hdg_tick(&hdg, gyro, (t & 15u) != 15u, &u);
        cm_mark_end();
        u_sum += (uint32_t)u;
    }
    hdg_get_status(&hdg, &st);
    put_kv(&p, "hdg: ticks=", (int64_t)HDG_BENCH_TICKS);
    put_kv(&p, " u_sum=", (int64_t)u_sum);
    put_kv(&p, " psi_q27=", (int64_t)st.psi_q27);
    put_kv(&p, " u_q27=", (int64_t)u);
    *p++ = '\n';
    *p = '\0';
    cm_sh_write0(line);
    return 0;
}
