/* simcore: the per-step work of the cpgwalk NAO simulator, in C so that a step costs no Python
 * callback. Python (sim/world.py) builds the ODE bodies, geoms and joints through cffi and fills
 * the handles and parameters below; sim_step() then runs whole batches of physics steps:
 * servo -> drag -> push -> collision (near callback) -> dWorldStep -> sensors -> record, where the
 * servo is either a P loop inside the step (SIM_LOOP_IN_STEP) or the server's agent loop
 * (SIM_LOOP_SERVER: realise the answer received, step, perceive; the agent answers with agent_servo).
 * All quantities SI (m, kg, s, rad, N, N·m). */
#ifndef SIMCORE_H
#define SIMCORE_H

#include <ode/ode.h>

#include "agent_servo.h"

#define SIM_MAX_BODIES 32
#define SIM_MAX_JOINTS 32
#define SIM_MAX_GEOMS 32
#define SIM_MAX_CONTACTS 4           /* contact points per geom pair (SimSpark: dCollide max 4) */
#define SIM_OUT_MAX 640              /* doubles in one sensor frame (layout: sim_layout) */

/* Who turns servo targets into hinge-motor velocities (sim_t.agent_loop, see sim_step). */
#define SIM_LOOP_IN_STEP 0           /* a P servo inside the physics step on the exact angle, no delay */
#define SIM_LOOP_SERVER 1            /* the server's agent loop: agent servo on the printed angles, two-cycle delay */
#define SIM_LOOP_EXTERNAL 2          /* the server side alone: velocity commands come from outside (sim_t.ext_vel) */

typedef struct {
    /* --- ODE handles, set by the builder --- */
    dWorldID world;
    dSpaceID space;                  /* the robot's geoms only: never collided with itself */
    dGeomID ground;                  /* plane z = 0, not in `space` */
    dJointGroupID contacts;
    int n_bodies, n_joints;
    dBodyID body[SIM_MAX_BODIES];
    double body_mass[SIM_MAX_BODIES];
    dJointID joint[SIM_MAX_JOINTS];
    int imu_body;                    /* index into body[] */
    int foot_body[2];                /* right, left */
    dGeomID foot_geom[2];

    /* --- parameters --- */
    int agent_loop;                  /* SIM_LOOP_* */
    agent_servo_t agent;             /* SIM_LOOP_SERVER: the agent's servo (kp, prediction, target clamp) */
    double dt;                       /* s per step */
    int quickstep;                   /* 0: dWorldStep (SimSpark), 1: dWorldQuickStep */
    double kp;                       /* servo gain, 1/s: commanded rad/s per rad of error */
    double vmax[SIM_MAX_JOINTS];     /* rad/s clamp of the commanded velocity */
    double lo[SIM_MAX_JOINTS], hi[SIM_MAX_JOINTS];  /* rad, the hinge stops */
    int limit_quirk;                 /* 1: like SimSpark, no new command while not strictly inside (lo, hi) */
    int clamp_targets;               /* 1: targets are clamped to [lo + margin, hi - margin] */
    double target_margin;            /* rad, keeps a servo off its stop (see servo()) */
    double lin_drag, ang_drag;       /* N·s/m, N·m·s/rad, on every body */
    double soft_erp, soft_cfm, slip; /* robot-ground contact surface (mu = dInfinity) */
    int max_contacts;                /* per geom pair, <= SIM_MAX_CONTACTS */
    double gravity[3];               /* m/s², for the accelerometer */
    double fall_height;              /* m: torso centre below this = fallen */
    double fall_cos_tilt;            /* torso z axis · world z below this = fallen */

    /* --- inputs --- */
    double target[SIM_MAX_JOINTS];   /* rad, servo targets */
    double ext_vel[SIM_MAX_JOINTS];  /* SIM_LOOP_EXTERNAL: rad/s commands received for the next cycle ... */
    unsigned char ext_have[SIM_MAX_JOINTS];  /* ... for the joints flagged here (cleared once realised) */
    double push_force[3];            /* N, world frame, applied at the torso centre ... */
    int push_steps;                  /* ... for this many more steps */

    /* --- state --- */
    double vel_cmd[SIM_MAX_JOINTS];  /* rad/s, the value last written to dParamVel */
    double answer[SIM_MAX_JOINTS];   /* SIM_LOOP_SERVER: rad/s the agent sent in the last step, as read by the server */
    double pending[SIM_MAX_JOINTS];  /* SIM_LOOP_SERVER: the answer the server realises at the start of the next step */
    int have_pending;                /* 0 after a reset: the server has received nothing yet */
    double perc_q[SIM_MAX_JOINTS];   /* rad, the angles of the perception the agent holds (as printed) */
    double acc_prev[3];              /* server timing: the accelerometer value its next perception carries */
    double prev_vel[3];              /* torso linear velocity after the previous step */
    long steps;
    double time;
    int fallen;                      /* latched until reset */
    double fall_time;                /* s, when it was first detected */
    int n_contacts;                  /* robot-ground contact points in the last step */
    dJointFeedback jfb[SIM_MAX_JOINTS];
    dJointFeedback cfb[2][SIM_MAX_CONTACTS];
    double cpos[2][SIM_MAX_CONTACTS][3];
    int nfc[2];
    int broken;                      /* an ODE error or a divergence happened: rebuild the world */
    int ode_errno;
    char ode_error[256];             /* the message of that error */
    long ode_messages;               /* ODE warnings (e.g. LCP) seen in steps */
    char ode_last_message[256];

    /* --- one sensor frame; offsets into out[] are set by sim_layout() --- */
    int n_out;
    int off_time, off_q, off_dq, off_effort, off_target, off_cmd, off_gyro, off_acc;
    int off_foot_force, off_foot_cop, off_foot_n, off_torso_pos, off_torso_quat;
    int off_torso_vel, off_torso_angvel, off_com, off_fallen, off_body_pos, off_body_quat;
    double out[SIM_OUT_MAX];
} sim_t;

#define SIM_E_BROKEN (-1)            /* the world is broken from an earlier error */
#define SIM_E_ODE (-2)               /* ODE reported an error / failed assertion (see ode_error) */
#define SIM_E_DIVERGED (-3)          /* a body's state became non-finite or huge */

/* Installs ODE's error/debug/message handlers (process-wide; call once after dInitODE2). */
void sim_install_handlers(void);
sim_t *sim_new(void);
void sim_free(sim_t *s);
/* Computes the frame layout, attaches the joint feedback; call once the handles are set.
 * Returns 0, or -1 if the model exceeds the static limits. */
int sim_layout(sim_t *s);
/* Destroys the ODE world, spaces (with their geoms) and contact group held in s. */
void sim_destroy_world(sim_t *s);
/* Recomputes the sensor frame from the current state (after a reset), without stepping; in the
 * server loop this is the perception the agent holds before the first step. */
void sim_sense(sim_t *s);
/* Restarts the clock (steps, time, fall flag) and keeps everything else: the server loop's pipeline
 * (the answer in flight, the perception held, the accelerometer's previous value) survives a settle. */
void sim_restart_clock(sim_t *s);
/* Runs n steps. targets: NULL (keep s->target) or n x n_joints rad, row k used in step k.
 * rec: NULL or room for n x n_out doubles, frame k written after step k.
 * stop_on_fall: return early after the step in which the fall is detected.
 * Returns the number of steps done (frames up to it are valid), or a negative SIM_E_*. */
int sim_step(sim_t *s, int n, const double *targets, double *rec, int stop_on_fall);

#endif
