/* simcore: see simcore.h. Numbers and behaviours cited from the JSON files in sim/reference/ (SimSpark:
 * physics.json, including its timing.cycle_order for the server's agent loop). */
#include "simcore.h"

#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ODE reports errors and failed internal assertions through process-wide handlers without a user
 * pointer, and by default aborts the process (e.g. on a NaN state). The handlers below jump back
 * to the sim_step() that is running on this thread, which marks the world broken and returns an
 * error; the world must then be rebuilt. Thread-local so that worlds on other threads are safe. */
static __thread sim_t *tl_active;
static __thread jmp_buf tl_jmp;

static void ode_fatal(int num, const char *msg, va_list ap)
{
    sim_t *s = tl_active;
    if (s == NULL) {   /* outside a step (building): record and carry on, nothing to unwind */
        return;
    }
    s->ode_errno = num;
    vsnprintf(s->ode_error, sizeof s->ode_error, msg, ap);
    longjmp(tl_jmp, 1);
}

/* ODE messages (e.g. LCP solver warnings) are counted, the last one kept, not printed. */
static void ode_message(int num, const char *msg, va_list ap)
{
    sim_t *s = tl_active;
    (void)num;
    if (s != NULL) {
        s->ode_messages++;
        vsnprintf(s->ode_last_message, sizeof s->ode_last_message, msg, ap);
    }
}

void sim_install_handlers(void)
{
    dSetErrorHandler(ode_fatal);
    dSetDebugHandler(ode_fatal);
    dSetMessageHandler(ode_message);
}

sim_t *sim_new(void)
{
    sim_t *s = (sim_t *)calloc(1, sizeof(sim_t));
    return s;
}

void sim_free(sim_t *s)
{
    if (s != NULL) {
        sim_destroy_world(s);
        free(s);
    }
}

void sim_destroy_world(sim_t *s)
{
    if (s->contacts != NULL) dJointGroupDestroy(s->contacts);
    if (s->ground != NULL) dGeomDestroy(s->ground);
    if (s->space != NULL) dSpaceDestroy(s->space);   /* cleanup mode: destroys its geoms */
    if (s->world != NULL) dWorldDestroy(s->world);   /* and every body and joint */
    s->contacts = NULL;
    s->ground = NULL;
    s->space = NULL;
    s->world = NULL;
}

int sim_layout(sim_t *s)
{
    int o = 0, J = s->n_joints, B = s->n_bodies, i;
    if (J < 1 || J > SIM_MAX_JOINTS || B < 1 || B > SIM_MAX_BODIES) return -1;
    if (s->max_contacts < 1 || s->max_contacts > SIM_MAX_CONTACTS) return -1;
    s->off_time = o; o += 1;
    s->off_q = o; o += J;
    s->off_dq = o; o += J;
    s->off_effort = o; o += J;
    s->off_target = o; o += J;
    s->off_cmd = o; o += J;
    s->off_gyro = o; o += 3;
    s->off_acc = o; o += 3;
    s->off_foot_force = o; o += 6;
    s->off_foot_cop = o; o += 6;
    s->off_foot_n = o; o += 2;
    s->off_torso_pos = o; o += 3;
    s->off_torso_quat = o; o += 4;
    s->off_torso_vel = o; o += 3;
    s->off_torso_angvel = o; o += 3;
    s->off_com = o; o += 3;
    s->off_fallen = o; o += 1;
    s->off_body_pos = o; o += 3 * B;
    s->off_body_quat = o; o += 4 * B;
    if (o > SIM_OUT_MAX) return -1;
    s->n_out = o;
    for (i = 0; i < J; i++) {
        memset(&s->jfb[i], 0, sizeof s->jfb[i]);
        dJointSetFeedback(s->joint[i], &s->jfb[i]);
        s->vel_cmd[i] = 0.0;
        s->answer[i] = 0.0;
        s->pending[i] = 0.0;
        s->perc_q[i] = 0.0;
        s->ext_have[i] = 0;
        s->agent.last[i] = 0.0;
    }
    s->have_pending = 0;
    memset(s->prev_vel, 0, sizeof s->prev_vel);
    s->steps = 0;
    s->time = 0.0;
    s->fallen = 0;
    s->push_steps = 0;
    s->nfc[0] = s->nfc[1] = 0;
    return 0;
}

/* Robot geom vs ground. SimSpark's agent-ground surface: mu = dInfinity, soft ERP 0.4, soft CFM
 * 1e-4, slip 5e-3 in both directions, no bounce, no Approx1 (physics.json contact_surfaces). The
 * robot body is ODE body1 of the contact so that the feedback f1 is the force on the robot. */
static void near_cb(void *data, dGeomID o1, dGeomID o2)
{
    sim_t *s = (sim_t *)data;
    dGeomID g = (o1 == s->ground) ? o2 : o1;
    dContact c[SIM_MAX_CONTACTS];
    dBodyID b = dGeomGetBody(g);
    int n, i, foot = -1;
    if (g == s->foot_geom[0]) foot = 0;
    else if (g == s->foot_geom[1]) foot = 1;
    memset(c, 0, sizeof c);
    n = dCollide(g, s->ground, s->max_contacts, &c[0].geom, (int)sizeof(dContact));
    for (i = 0; i < n; i++) {
        dJointID j;
        c[i].surface.mode = dContactSoftERP | dContactSoftCFM | dContactSlip1 | dContactSlip2;
        c[i].surface.mu = dInfinity;
        c[i].surface.soft_erp = s->soft_erp;
        c[i].surface.soft_cfm = s->soft_cfm;
        c[i].surface.slip1 = s->slip;
        c[i].surface.slip2 = s->slip;
        j = dJointCreateContact(s->world, s->contacts, &c[i]);
        dJointAttach(j, b, NULL);
        if (foot >= 0 && s->nfc[foot] < SIM_MAX_CONTACTS) {
            int k = s->nfc[foot]++;
            dJointSetFeedback(j, &s->cfb[foot][k]);
            s->cpos[foot][k][0] = c[i].geom.pos[0];
            s->cpos[foot][k][1] = c[i].geom.pos[1];
            s->cpos[foot][k][2] = c[i].geom.pos[2];
        }
        s->n_contacts++;
    }
}

/* Position servo as RoboCup 3D agents build it on the velocity effector: command
 * kp * (target - angle), clamped to the joint's max speed, into the hinge motor (FMax set at build). */
static void servo(sim_t *s)
{
    int i;
    for (i = 0; i < s->n_joints; i++) {
        dJointID j = s->joint[i];
        double q = dJointGetHingeAngle(j);
        double t = s->target[i];
        double v;
        /* A position servo is not asked past its range: ODE tests a stop only at the start of a
         * step, so a joint driven at full speed into it overshoots by up to vmax*dt and bounces.
         * The margin keeps the joint strictly inside: a P loop converging onto the stop itself
         * ends up at it (rounding), where the quirk below then ignores every later command. */
        if (s->clamp_targets) {
            if (t > s->hi[i] - s->target_margin) t = s->hi[i] - s->target_margin;
            if (t < s->lo[i] + s->target_margin) t = s->lo[i] + s->target_margin;
        }
        v = s->kp * (t - q);
        if (v > s->vmax[i]) v = s->vmax[i];
        if (v < -s->vmax[i]) v = -s->vmax[i];
        /* SimSpark hingeeffector.cpp (2019 "exploding toes" fix): a new velocity is written only
         * while the angle is strictly inside (lo, hi); otherwise the previous one stays. */
        if (s->limit_quirk && !(q > s->lo[i] && q < s->hi[i])) continue;
        if (v != s->vel_cmd[i]) {
            dJointSetHingeParam(j, dParamVel, v);
            s->vel_cmd[i] = v;
        }
        /* SimSpark re-enables body1 (the child) when a non-zero velocity is commanded. */
        if (v != 0.0) dBodyEnable(dJointGetBody(j, 0));
    }
}

/* The server's HingeEffector::Realize for the commands received (have: NULL = every joint): the
 * value is a float, clamped to the joint's max speed, written straight into dParamVel only while
 * the angle is strictly inside (lo, hi) (otherwise the old velocity stays), and a non-zero command
 * re-enables the child body even when it was ignored. */
static void realize(sim_t *s, const double *v, const unsigned char *have)
{
    int i;
    for (i = 0; i < s->n_joints; i++) {
        dJointID j = s->joint[i];
        float f, m;
        double q;
        if (have != NULL && !have[i]) continue;
        f = (float)v[i];
        m = (float)s->vmax[i];
        if (f > m) f = m;
        if (f < -m) f = -m;
        q = dJointGetHingeAngle(j);
        if (!s->limit_quirk || (q > s->lo[i] && q < s->hi[i])) {
            dJointSetHingeParam(j, dParamVel, (double)f);
            s->vel_cmd[i] = (double)f;
        }
        if ((float)v[i] != 0.0f) dBodyEnable(dJointGetBody(j, 0));
    }
}

#define SIM_PI 3.14159265358979323846
#define RAD2DEG (180.0 / SIM_PI)     /* as Python's math.degrees */
#define DEG2RAD (SIM_PI / 180.0)     /* as the bridge's perception reader (sim/simspark/perception.py) */

/* A value as the server prints it: 2 decimals (nearbyint: ties to even, as the formatter). */
static double printed(double x)
{
    return nearbyint(x * 100.0) / 100.0;
}

/* The server's perception from the frame sense() filled (agent loops SERVER and EXTERNAL):
 * - the accelerometer is computed before the step (PrePhysicsUpdate) from the two previous states,
 *   so a perception carries the value our sense() computed one step earlier;
 * - SERVER only, what the agent reads: HJ angles to 0.01 deg, GYR to 0.01 deg/s, ACC and FRP to
 *   0.01, and dq as the bridge makes it, the difference of successive printed angles over dt. */
static void perceive(sim_t *s, int stepped)
{
    double *o = s->out, a[3];
    int i;
    memcpy(a, &o[s->off_acc], sizeof a);
    if (stepped) memcpy(&o[s->off_acc], s->acc_prev, sizeof a);
    memcpy(s->acc_prev, a, sizeof a);
    if (s->agent_loop != SIM_LOOP_SERVER) return;
    for (i = 0; i < s->n_joints; i++) {
        double q = printed(o[s->off_q + i] * RAD2DEG) * DEG2RAD;
        o[s->off_dq + i] = stepped ? (q - s->perc_q[i]) / s->dt : 0.0;
        o[s->off_q + i] = q;
        s->perc_q[i] = q;
    }
    for (i = 0; i < 3; i++) {
        o[s->off_gyro + i] = printed(o[s->off_gyro + i] * RAD2DEG) * DEG2RAD;
        o[s->off_acc + i] = printed(o[s->off_acc + i]);
    }
    for (i = 0; i < 6; i++) {
        o[s->off_foot_force + i] = printed(o[s->off_foot_force + i]);
        o[s->off_foot_cop + i] = printed(o[s->off_foot_cop + i]);
    }
}

/* One cycle's agent side and the server's realize, in the server's order (physics.json
 * timing.cycle_order: realise the actions received -> send the perception of the previous cycle ->
 * step -> compute perceptions). The agent answers the perception it holds (p_{k-1}, sent at the
 * start of this cycle) with this step's targets; the server realises that answer at the start of
 * the *next* cycle, so it acts in step k+1 and first shows in p_{k+1}: stamped T + 0.04 for the
 * answer to the perception stamped T. (The server keeps p_k one cycle before sending it; here the
 * answer waits that cycle instead: the same sequence, with the physics and the perception at the
 * same instant.) */
static void agent_cycle(sim_t *s)
{
    double v[SIM_MAX_JOINTS];
    int i;
    if (s->agent_loop == SIM_LOOP_EXTERNAL) {
        realize(s, s->ext_vel, s->ext_have);
        memset(s->ext_have, 0, sizeof s->ext_have);
        return;
    }
    agent_servo_command(&s->agent, s->perc_q, s->target, NULL, v);
    for (i = 0; i < s->n_joints; i++) s->answer[i] = agent_wire_velocity(v[i]);
    if (s->have_pending) realize(s, s->pending, NULL);
    memcpy(s->pending, s->answer, sizeof(double) * (size_t)s->n_joints);
    s->have_pending = 1;
}

/* SimSpark DragController: before every step F -= k_lin v, T -= k_ang w on every part. */
static void drag(sim_t *s)
{
    int i;
    for (i = 0; i < s->n_bodies; i++) {
        dBodyID b = s->body[i];
        const dReal *v, *w;
        if (!dBodyIsEnabled(b)) continue;   /* a disabled body is at rest: no drag to add */
        v = dBodyGetLinearVel(b);
        w = dBodyGetAngularVel(b);
        dBodyAddForce(b, -s->lin_drag * v[0], -s->lin_drag * v[1], -s->lin_drag * v[2]);
        dBodyAddTorque(b, -s->ang_drag * w[0], -s->ang_drag * w[1], -s->ang_drag * w[2]);
    }
}

/* r = R^T v: a world vector in the body frame (R is ODE's 3x4 row-major rotation). */
static void to_local(const dReal *R, const double *v, double *r)
{
    r[0] = R[0] * v[0] + R[4] * v[1] + R[8] * v[2];
    r[1] = R[1] * v[0] + R[5] * v[1] + R[9] * v[2];
    r[2] = R[2] * v[0] + R[6] * v[1] + R[10] * v[2];
}

static void cross(const double *a, const double *b, double *r)
{
    r[0] = a[1] * b[2] - a[2] * b[1];
    r[1] = a[2] * b[0] - a[0] * b[2];
    r[2] = a[0] * b[1] - a[1] * b[0];
}

/* Force-resistance perceptor of one foot, like SimSpark's FRP: the sum of the contact forces on
 * the foot and the |f|-weighted mean contact point, both in the foot frame (point relative to the
 * foot centre). */
static void foot_sensor(sim_t *s, int f, int with_contacts)
{
    dBodyID b = s->body[s->foot_body[f]];
    const dReal *R = dBodyGetRotation(b);
    const dReal *p = dBodyGetPosition(b);
    double F[3] = {0, 0, 0}, C[3] = {0, 0, 0}, wsum = 0.0, lf[3], lc[3], d[3];
    int k, n = with_contacts ? s->nfc[f] : 0;
    for (k = 0; k < n; k++) {
        const dReal *f1 = s->cfb[f][k].f1;
        double w = sqrt(f1[0] * f1[0] + f1[1] * f1[1] + f1[2] * f1[2]);
        F[0] += f1[0]; F[1] += f1[1]; F[2] += f1[2];
        C[0] += w * s->cpos[f][k][0]; C[1] += w * s->cpos[f][k][1]; C[2] += w * s->cpos[f][k][2];
        wsum += w;
    }
    to_local(R, F, lf);
    if (wsum > 0.0) {
        d[0] = C[0] / wsum - p[0]; d[1] = C[1] / wsum - p[1]; d[2] = C[2] / wsum - p[2];
        to_local(R, d, lc);
    } else {
        lc[0] = lc[1] = lc[2] = 0.0;
    }
    memcpy(&s->out[s->off_foot_force + 3 * f], lf, sizeof lf);
    memcpy(&s->out[s->off_foot_cop + 3 * f], lc, sizeof lc);
    s->out[s->off_foot_n + f] = (double)n;
}

/* Fills out[] from the state. stepped: 1 after a step (contacts, feedback, accelerometer valid). */
static void sense(sim_t *s, int stepped)
{
    double *o = s->out, mtot = 0.0, com[3] = {0, 0, 0};
    int i;
    o[s->off_time] = s->time;
    for (i = 0; i < s->n_joints; i++) {
        dJointID j = s->joint[i];
        dBodyID b1 = dJointGetBody(j, 0);
        const dReal *p1 = dBodyGetPosition(b1);
        const dJointFeedback *fb = &s->jfb[i];
        dVector3 a, ax;
        double r[3], m[3], t[3];
        o[s->off_q + i] = dJointGetHingeAngle(j);
        o[s->off_dq + i] = dJointGetHingeAngleRate(j);
        /* effort: the joint's torque on the child about the hinge axis through the anchor
         * (motor plus stop). ODE reports t1 about the child's centre, so take off the moment of
         * the constraint force f1, which acts at the anchor. */
        dJointGetHingeAnchor(j, a);
        dJointGetHingeAxis(j, ax);
        r[0] = a[0] - p1[0]; r[1] = a[1] - p1[1]; r[2] = a[2] - p1[2];
        cross(r, fb->f1, m);
        t[0] = fb->t1[0] - m[0]; t[1] = fb->t1[1] - m[1]; t[2] = fb->t1[2] - m[2];
        o[s->off_effort + i] = stepped ? (t[0] * ax[0] + t[1] * ax[1] + t[2] * ax[2]) : 0.0;
        o[s->off_target + i] = s->target[i];
        o[s->off_cmd + i] = s->vel_cmd[i];
    }
    {
        dBodyID t = s->body[s->imu_body];
        const dReal *R = dBodyGetRotation(t), *v = dBodyGetLinearVel(t), *w = dBodyGetAngularVel(t);
        const dReal *p = dBodyGetPosition(t), *q = dBodyGetQuaternion(t);
        double wv[3] = {w[0], w[1], w[2]}, acc[3] = {0, 0, 0};
        to_local(R, wv, &o[s->off_gyro]);
        /* SimSpark Accelerometer: ((v_t - v_{t-1}) / dt - g) in the torso frame; +9.81 z at rest */
        if (stepped) {
            acc[0] = (v[0] - s->prev_vel[0]) / s->dt;
            acc[1] = (v[1] - s->prev_vel[1]) / s->dt;
            acc[2] = (v[2] - s->prev_vel[2]) / s->dt;
        }
        acc[0] -= s->gravity[0]; acc[1] -= s->gravity[1]; acc[2] -= s->gravity[2];
        to_local(R, acc, &o[s->off_acc]);
        s->prev_vel[0] = v[0]; s->prev_vel[1] = v[1]; s->prev_vel[2] = v[2];
        for (i = 0; i < 3; i++) {
            o[s->off_torso_pos + i] = p[i];
            o[s->off_torso_vel + i] = v[i];
            o[s->off_torso_angvel + i] = w[i];
        }
        for (i = 0; i < 4; i++) o[s->off_torso_quat + i] = q[i];
        if (!s->fallen && (p[2] < s->fall_height || R[10] < s->fall_cos_tilt)) {
            s->fallen = 1;
            s->fall_time = s->time;
        }
    }
    foot_sensor(s, 0, stepped);
    foot_sensor(s, 1, stepped);
    for (i = 0; i < s->n_bodies; i++) {
        const dReal *p = dBodyGetPosition(s->body[i]), *q = dBodyGetQuaternion(s->body[i]);
        double *bp = &o[s->off_body_pos + 3 * i], *bq = &o[s->off_body_quat + 4 * i];
        bp[0] = p[0]; bp[1] = p[1]; bp[2] = p[2];
        bq[0] = q[0]; bq[1] = q[1]; bq[2] = q[2]; bq[3] = q[3];
        com[0] += s->body_mass[i] * p[0];
        com[1] += s->body_mass[i] * p[1];
        com[2] += s->body_mass[i] * p[2];
        mtot += s->body_mass[i];
    }
    for (i = 0; i < 3; i++) o[s->off_com + i] = com[i] / mtot;
    o[s->off_fallen] = (double)s->fallen;
}

void sim_sense(sim_t *s)
{
    sense(s, 0);
    if (s->agent_loop != SIM_LOOP_IN_STEP) perceive(s, 0);
}

void sim_restart_clock(sim_t *s)
{
    s->steps = 0;
    s->time = 0.0;
    s->fallen = 0;
    s->fall_time = 0.0;
    s->out[s->off_time] = 0.0;
    s->out[s->off_fallen] = 0.0;
}

static int finite3(const dReal *p)
{
    return isfinite(p[0]) && isfinite(p[1]) && isfinite(p[2])
        && fabs(p[0]) < 1e6 && fabs(p[1]) < 1e6 && fabs(p[2]) < 1e6;
}

int sim_step(sim_t *s, int n, const double *targets, double *rec, int stop_on_fall)
{
    volatile int k = 0;
    int i;
    if (s->broken || s->world == NULL) return SIM_E_BROKEN;
    tl_active = s;
    if (setjmp(tl_jmp) != 0) {
        tl_active = NULL;
        s->broken = 1;
        return SIM_E_ODE;
    }
    for (k = 0; k < n; k++) {
        if (targets != NULL)
            memcpy(s->target, targets + (size_t)k * (size_t)s->n_joints, sizeof(double) * (size_t)s->n_joints);
        if (s->agent_loop == SIM_LOOP_IN_STEP) servo(s);
        else agent_cycle(s);
        drag(s);
        if (s->push_steps > 0) {
            dBodyID t = s->body[s->imu_body];
            dBodyEnable(t);
            dBodyAddForce(t, s->push_force[0], s->push_force[1], s->push_force[2]);
            s->push_steps--;
        }
        s->nfc[0] = s->nfc[1] = 0;
        s->n_contacts = 0;
        dSpaceCollide2((dGeomID)s->space, s->ground, s, near_cb);
        if (s->quickstep) dWorldQuickStep(s->world, s->dt);
        else dWorldStep(s->world, s->dt);
        dJointGroupEmpty(s->contacts);
        for (i = 0; i < s->n_bodies; i++) {
            if (!finite3(dBodyGetPosition(s->body[i])) || !finite3(dBodyGetLinearVel(s->body[i]))) {
                tl_active = NULL;
                s->broken = 1;
                snprintf(s->ode_error, sizeof s->ode_error, "body %d diverged (non-finite or huge state)", i);
                return SIM_E_DIVERGED;
            }
        }
        s->steps++;
        s->time = (double)s->steps * s->dt;   /* no accumulated rounding */
        sense(s, 1);
        if (s->agent_loop != SIM_LOOP_IN_STEP) perceive(s, 1);
        if (rec != NULL) memcpy(rec + (size_t)k * (size_t)s->n_out, s->out, sizeof(double) * (size_t)s->n_out);
        if (stop_on_fall && s->fallen) {
            tl_active = NULL;
            return k + 1;
        }
    }
    tl_active = NULL;
    return n;
}
