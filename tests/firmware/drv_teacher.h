/* drv_teacher.h - the walking-like teacher of tests/firmware/walk_teacher.py, for the C test and
 * benchmark drivers (test code: it may use libm; the controller never does). Joint j of n:
 * the six-joint walk (hip, knee, ankle of the left leg, then the right leg half a period
 * behind), repeated for j >= 6 with a slightly smaller swing and an offset. */
#ifndef DRV_TEACHER_H
#define DRV_TEACHER_H
#include <math.h>

static inline double drv_walk(double t, double freq_hz, unsigned j)
{
    static const double off[3] = {-0.35, 0.60, -0.30};
    static const double amp[3][3] = {{0.35, 0.08, 0.03}, {0.40, 0.15, 0.05}, {0.20, 0.07, 0.03}};
    static const double phs[3][3] = {{0.0, 0.5, 1.0}, {1.2, 2.0, 0.3}, {2.5, 0.7, 1.9}};
    const double pi = 3.14159265358979323846;
    const unsigned leg = (j % 6u) / 3u, joint = j % 3u, rep = j / 6u;
    const double p = 2.0 * pi * freq_hz * t - pi * leg;
    double v = off[joint];
    unsigned k;
    for (k = 0; k < 3u; k++) {
        v += amp[joint][k] * cos((k + 1.0) * p + phs[joint][k]);
    }
    return v * (1.0 - 0.03 * rep) + 0.05 * rep;
}

static inline int32_t drv_q27(double x) { return (int32_t)lrint(x * 134217728.0); }
#endif
