/* agent_servo: see agent_servo.h. */
#include "agent_servo.h"

#include <math.h>
#include <stddef.h>

void agent_servo_command(agent_servo_t *a, const double *q, const double *target,
                         const unsigned char *have, double *v)
{
    int i;
    for (i = 0; i < a->n; i++) {
        double r, qe, u;
        if (have != NULL && !have[i]) {
            u = 0.0;
        } else {
            r = target[i];
            if (r > a->hi[i]) r = a->hi[i];
            if (r < a->lo[i]) r = a->lo[i];
            qe = a->predict ? q[i] + a->dt * a->last[i] : q[i];
            u = a->kp * (r - qe);
            if (u > a->vmax) u = a->vmax;
            if (u < -a->vmax) u = -a->vmax;
        }
        a->last[i] = u;
        v[i] = u;
    }
}

double agent_wire_velocity(double v)
{
    /* "%.6f" then strtod: n / 1e6 with n the rounded integer is the correctly rounded double of
     * the decimal n * 1e-6, which is what the reader gets. nearbyint rounds ties to even, as the
     * formatter does on an exact tie. */
    return nearbyint(v * 1e6) / 1e6;
}
