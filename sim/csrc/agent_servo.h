/* agent_servo: the position servo a RoboCup 3D agent builds on the server's velocity effectors.
 *
 * One implementation for both sides of the project: our simulator's server loop (simcore.c,
 * agent_loop "server") calls it every cycle, and the bridge to the real rcssserver3d
 * (sim/agent_servo.py VelocityServos, used by sim/simspark/device.py) calls it through cffi.
 *
 * Per joint, on the angle the agent perceived (rad, as printed by the server) and its target (rad):
 *     r     = clamp(target, lo, hi)                   the range shrunk by a margin (stops lock joints)
 *     q_eff = q + dt * last   (predict)  or  q         the angle when the command will take effect
 *     v     = clamp(kp * (r - q_eff), +-vmax)           rad/s, the effector value
 * `last` is the previous command of the same joint (what the joint moves at until the new command is
 * realised, one cycle later). A joint without a target or an angle is sent 0. */
#ifndef AGENT_SERVO_H
#define AGENT_SERVO_H

#define AGENT_SERVO_MAX 32

typedef struct {
    int n;                              /* joints */
    double kp;                          /* 1/s: rad/s commanded per rad of error */
    double vmax;                        /* rad/s, the agent's own clamp */
    double dt;                          /* s, the server cycle */
    int predict;                        /* 1: the P law acts on q + dt * last */
    double lo[AGENT_SERVO_MAX];         /* rad, target clamp: lower stop + margin */
    double hi[AGENT_SERVO_MAX];         /* rad, upper stop - margin */
    double last[AGENT_SERVO_MAX];       /* rad/s, the previous command (0 after a reset) */
} agent_servo_t;

/* One answer. q, target: n rad; have: NULL (all joints have both) or n flags (0: send 0 rad/s);
 * v: n rad/s out. Updates a->last. */
void agent_servo_command(agent_servo_t *a, const double *q, const double *target,
                         const unsigned char *have, double *v);

/* A velocity as the agent writes it into its message: fixed point with 6 decimals
 * (sim/simspark/sexp.py format_expr), i.e. the nearest double to that decimal. */
double agent_wire_velocity(double v);

#endif
