/* ctrl_app.c - the controller application: frames in, one CPG tick per SYNC, frames out. */
#include "ctrl_app.h"

#include <string.h>

#define LOG(c, lvl, ev, a, b)                                                                   \
    do {                                                                                        \
        if ((c)->port->log != 0)                                                                \
            (c)->port->log((c)->port->user, (lvl), (ev), (int32_t)(a), (int32_t)(b));           \
    } while (0)

/* canonical indices of the default joints: rlj3 rlj4 rlj5 llj3 llj4 llj5 */
static const uint8_t ctrl_pitch_joints[6] = {12u, 13u, 14u, 18u, 19u, 20u};

static uint32_t sat_inc(uint32_t v) { return v == UINT32_MAX ? v : v + 1u; }

static uint32_t sat_add(uint32_t v, uint32_t d) { return v > UINT32_MAX - d ? UINT32_MAX : v + d; }

static uint16_t sat_u16(uint32_t v) { return v > 0xFFFFu ? (uint16_t)0xFFFFu : (uint16_t)v; }

static uint8_t sat_u8(uint32_t v) { return v > 0xFFu ? (uint8_t)0xFFu : (uint8_t)v; }

/* log a counter on its 1st, 10th, 100th, ... occurrence (the heading reflex's stale run) */
static int decade(uint32_t n)
{
    while (n >= 10u && n % 10u == 0u)
        n /= 10u;
    return n == 1u;
}

/* ---- rate-limited log lines: a flood of frames must not become a flood of lines ----
 * The first event of a kind is logged at once; later ones within a second (of ticks) are only
 * counted, and one line per second says how many were not shown. Ticks, not a clock: the log
 * stays deterministic in lockstep. */
static const char *const log_more_text[CTRL_N_LOG] = {
    "rx: malformed frames ignored, lines not shown (a=not shown, b=malformed so far)",
    "rx: frames of another producer ignored, lines not shown (a=not shown, b=foreign so far)",
    "rx: EMCY from nodes, lines not shown (a=not shown, b=EMCY received so far)",
    "rx: commands dropped (queue full), lines not shown (a=not shown, b=dropped so far)",
    "rx: SYNC counter jumps, lines not shown (a=not shown, b=jumps so far)",
    "commands done, lines not shown (a=not shown, b=done so far)",
    "commands refused, lines not shown (a=not shown, b=refused so far)",
    "commands failed, lines not shown (a=not shown, b=failed so far)",
};

static void log_more(ctrl_t *c, unsigned k)
{
    ctrl_ratelog_t *r = &c->logs[k];
    LOG(c, k == CTRL_LOG_CMD_DONE ? PORT_LOG_INFO : PORT_LOG_WARN, log_more_text[k], r->quiet, r->total);
    r->quiet = 0u;
    r->next = sat_add(c->n.ticks, c->ticks_per_s);
    c->log_quiet = (uint8_t)(c->log_quiet & ~(1u << k));
}

/* one event of kind k: 1 when its own line may be logged now */
static int log_take(ctrl_t *c, unsigned k)
{
    ctrl_ratelog_t *r = &c->logs[k];
    r->total = sat_inc(r->total);
    if (c->n.ticks < r->next) {
        r->quiet = sat_inc(r->quiet);
        c->log_quiet = (uint8_t)(c->log_quiet | (1u << k));
        return 0;
    }
    if (r->quiet != 0u)
        log_more(c, k);
    r->next = sat_add(c->n.ticks, c->ticks_per_s);
    return 1;
}

/* end of a tick: the "not shown" line of every kind whose second is over */
static void log_flush(ctrl_t *c)
{
    unsigned k;
    for (k = 0u; k < CTRL_N_LOG; k++)
        if ((((unsigned)c->log_quiet >> k) & 1u) && c->n.ticks >= c->logs[k].next)
            log_more(c, k);
}

void ctrl_default_config(ctrl_config_t *cfg)
{
    unsigned j;
    if (cfg == 0)
        return;
    memset(cfg, 0, sizeof *cfg);
    cfg->layout = (uint8_t)CPG_LAYOUT_TWO_LAYER;
    cfg->n_joints = 6u;
    for (j = 0u; j < 6u; j++)
        cfg->joint[j] = ctrl_pitch_joints[j];
    cfg->rhythm_joint = 0u;
    cfg->produce_sync = 0u;
    cfg->tick_us = 20000u;
    cfg->watch_mask = (1u << PROTO_N_SERVOS) - 1u;
    cfg->watchdog_ticks = 3u;
    cfg->heartbeat_ticks = 50u;
    cfg->stop_ramp_ticks = 250u; /* 5 s: measured on the simulated NAO (firmware/app/README.md) */
}

static int check_config(const ctrl_config_t *cfg)
{
    unsigned i, k;
    if (cfg->n_joints < 1u || cfg->n_joints > PROTO_N_SERVOS || cfg->n_joints > CPG_MAX_JOINTS)
        return CTRL_E_CONFIG;
    for (i = 0u; i < cfg->n_joints; i++) {
        if (cfg->joint[i] >= PROTO_N_SERVOS)
            return CTRL_E_CONFIG;
        for (k = 0u; k < i; k++)
            if (cfg->joint[k] == cfg->joint[i])
                return CTRL_E_CONFIG;
    }
    if (cfg->rhythm_joint >= cfg->n_joints)
        return CTRL_E_CONFIG;
    if (cfg->tick_us < 1000u || cfg->tick_us > 100000u || cfg->tick_us % 1000u != 0u)
        return CTRL_E_CONFIG;
    if (cfg->watchdog_ticks < 1u || cfg->watchdog_ticks > 1000u)
        return CTRL_E_CONFIG;
    if ((cfg->watch_mask >> PROTO_N_SERVOS) != 0u)
        return CTRL_E_CONFIG;
    if (cfg->stop_ramp_ticks > 1000u)
        return CTRL_E_CONFIG;
    for (i = 0u; i < PROTO_N_SERVOS; i++)
        if (cfg->home[i] < proto_joint_lo(i) || cfg->home[i] > proto_joint_hi(i))
            return CTRL_E_CONFIG;
    return CTRL_OK;
}

int ctrl_init(ctrl_t *c, const ctrl_config_t *cfg, const port_t *port)
{
    cpg_config_t cc;
    hdg_config_t hc;
    unsigned i;
    int rc;
    if (c == 0 || cfg == 0 || port == 0 || port->can_tx == 0)
        return CTRL_E_NULL;
    rc = check_config(cfg);
    if (rc != CTRL_OK)
        return rc;
    if (cpg_default_config(&cc, (cpg_layout_t)cfg->layout, cfg->n_joints) != CPG_OK)
        return CTRL_E_CONFIG;
    memset(c, 0, sizeof *c);
    c->cfg = *cfg;
    c->port = port;
    c->ticks_per_s = 1000000u / cfg->tick_us;
    fix_ctx_init(&c->fx);
    cc.tick_us = cfg->tick_us;
    cc.substeps = (uint16_t)(cfg->tick_us / 1000u); /* 1 ms oscillator steps (firmware/core/README.md, "Fast gaits: 20 ms ticks, 1 ms steps") */
    cc.rhythm_joint = cfg->rhythm_joint;
    for (i = 0u; i < cfg->n_joints; i++) {
        cc.lim_lo_q27[i] = fix_from_pos_bus(&c->fx, proto_joint_lo(cfg->joint[i]));
        cc.lim_hi_q27[i] = fix_from_pos_bus(&c->fx, proto_joint_hi(cfg->joint[i]));
        c->teach_banks = (uint8_t)(c->teach_banks | (1u << (cfg->joint[i] / PROTO_TEACH_PER_BANK)));
    }
    if (cpg_init(&c->cpg, &cc) != CPG_OK)
        return CTRL_E_CPG;
    hc.gain_q24 = cfg->hdg.gain_q24;
    hc.gain_i_q24 = cfg->hdg.gain_i_q24;
    hc.u_max_q27 = cfg->hdg.u_max_q27;
    hc.tick_us = cfg->tick_us;
    if (hdg_init(&c->hdg, &hc) != HDG_OK)
        return CTRL_E_CONFIG;
    c->hdg_on = (uint8_t)(hdg_active(&hc) ? 1u : 0u);
    c->hdg_slot[0] = c->hdg_slot[1] = 0xFFu;
    for (i = 0u; i < cfg->n_joints; i++) {
        if (cfg->joint[i] == CTRL_JOINT_RLJ1)
            c->hdg_slot[0] = (uint8_t)i;
        if (cfg->joint[i] == CTRL_JOINT_LLJ1)
            c->hdg_slot[1] = (uint8_t)i;
    }
    for (i = 0u; i < PROTO_N_SERVOS; i++)
        c->target[i] = cfg->home[i];
    return CTRL_OK;
}

static void tx(ctrl_t *c, const proto_msg_t *m)
{
    proto_frame_t f;
    if (proto_encode(m, &f) != PROTO_OK) {
        /* an out-of-range value would be a bug in this file; count it, never send garbage */
        c->n.tx_errors = sat_inc(c->n.tx_errors);
        return;
    }
    if (c->n_tx < CTRL_TX_MAX)
        c->tx[c->n_tx++] = f;
    if (c->port->can_tx(c->port->user, &f) != PORT_OK)
        c->n.tx_errors = sat_inc(c->n.tx_errors);
}

static void tx_heartbeat(ctrl_t *c, uint8_t state)
{
    proto_msg_t m;
    memset(&m, 0, sizeof m);
    m.kind = PROTO_MSG_HEARTBEAT;
    m.node = PROTO_NODE_CTRL;
    m.u.hb.state = state;
    tx(c, &m);
}

void ctrl_boot(ctrl_t *c)
{
    if (c == 0)
        return;
    c->n_tx = 0u;
    tx_heartbeat(c, PROTO_HB_BOOTUP);
    c->n_tx = 0u; /* not part of a tick */
}

void ctrl_heartbeat_preop(ctrl_t *c)
{
    if (c == 0)
        return;
    tx_heartbeat(c, PROTO_HB_PREOP);
    c->n_tx = 0u;
}

/* queues an EMCY for this tick's frames; of several, the most important one goes out */
static void emcy_queue(ctrl_t *c, uint8_t prio, uint16_t code, uint8_t info)
{
    if (prio <= c->emcy_prio)
        return;
    c->emcy_prio = prio;
    c->emcy_code = code;
    c->emcy_info = info;
}

/* what became of a command: CTRL_DIAG_CMD this tick, and an EMCY for a refusal or failure
 * (at most one per CTRL_EMCY_INHIBIT_US: a flood of forged commands gets counted, not echoed) */
static void cmd_result(ctrl_t *c, uint8_t command, uint8_t result)
{
    c->last_command = (uint8_t)(command <= PROTO_CMD_HOLD ? command : 0u);
    c->last_result = result;
    c->cmd_diag_due = 1u;
    if (result != PROTO_CMD_ACCEPTED && c->n.ticks >= c->emcy_answer_next)
        emcy_queue(c, 1u, (uint16_t)(PROTO_EMCY_CMD_ANSWER | result), command);
}

static int refuse(ctrl_t *c, uint8_t command, uint8_t reason, const char *why, int32_t b)
{
    c->n.refused[reason - 1u] = sat_inc(c->n.refused[reason - 1u]);
    cmd_result(c, command, reason);
    if (log_take(c, CTRL_LOG_CMD_REFUSED))
        LOG(c, PORT_LOG_WARN, why, command, b);
    return CTRL_E_REFUSED;
}

static void malformed(ctrl_t *c, const proto_frame_t *f, int rc)
{
    c->n.rx_malformed = sat_inc(c->n.rx_malformed);
    if (log_take(c, CTRL_LOG_MALFORMED))
        LOG(c, PORT_LOG_WARN,
            rc == PROTO_E_ID ? "rx: unknown frame ignored (a=id, b=count)"
            : rc == PROTO_E_LEN ? "rx: frame of wrong length ignored (a=id, b=count)"
                                : "rx: frame with out-of-range value ignored (a=id, b=count)",
            f->id, c->n.rx_malformed);
}

int ctrl_on_frame(ctrl_t *c, const proto_frame_t *f, uint8_t *sync_counter)
{
    proto_msg_t m;
    int rc;
    unsigned j, s;
    if (c == 0 || f == 0)
        return CTRL_RX_NONE;
    c->n.rx_frames = sat_inc(c->n.rx_frames);
    rc = proto_decode(f, &m);
    if (rc != PROTO_OK) {
        malformed(c, f, rc);
        return CTRL_RX_MALFORMED;
    }
    switch (m.kind) {
    case PROTO_MSG_SYNC:
        if (c->cfg.produce_sync) {
            /* two SYNC producers on one bus is a wiring/config fault: count, keep our timing */
            c->n.rx_foreign = sat_inc(c->n.rx_foreign);
            if (log_take(c, CTRL_LOG_FOREIGN))
                LOG(c, PORT_LOG_WARN, "rx: SYNC from another producer ignored (a=counter, b=count)",
                    m.u.sync.counter, c->n.rx_foreign);
            return CTRL_RX_NONE;
        }
        if (sync_counter != 0)
            *sync_counter = m.u.sync.counter;
        if (c->started && m.u.sync.counter == c->counter) {
            c->n.rx_duplicate = sat_inc(c->n.rx_duplicate);
            return CTRL_RX_SYNC_DUP;
        }
        return CTRL_RX_SYNC;
    case PROTO_MSG_SERVO_STATE:
        j = (unsigned)m.node - 1u;
        if (c->servo_seen[j] && c->servo[j].counter == m.u.servo_state.counter)
            c->n.rx_duplicate = sat_inc(c->n.rx_duplicate);
        c->servo[j] = m.u.servo_state;
        c->servo_seen[j] = 1u;
        return CTRL_RX_NONE;
    case PROTO_MSG_CTRL_TEACH:
        if (c->teach_valid[m.u.teach.bank] && c->teach_counter[m.u.teach.bank] == m.u.teach.counter)
            c->n.rx_duplicate = sat_inc(c->n.rx_duplicate);
        for (s = 0u; s < PROTO_TEACH_PER_BANK; s++) {
            j = (unsigned)m.u.teach.bank * PROTO_TEACH_PER_BANK + s;
            if (j < PROTO_N_SERVOS)
                c->teach[j] = m.u.teach.q[s];
        }
        c->teach_counter[m.u.teach.bank] = m.u.teach.counter;
        c->teach_valid[m.u.teach.bank] = 1u;
        c->teach_ever = 1u;
        return CTRL_RX_NONE;
    case PROTO_MSG_CTRL_CMD:
        if (c->n_cmd < CTRL_CMD_QUEUE) {
            c->cmdq[c->n_cmd++] = m.u.cmd;
        } else {
            c->n.commands = sat_inc(c->n.commands);
            c->n.refused[PROTO_CMD_REFUSED_QUEUE - 1u] = sat_inc(c->n.refused[PROTO_CMD_REFUSED_QUEUE - 1u]);
            cmd_result(c, m.u.cmd.command, PROTO_CMD_REFUSED_QUEUE);
            if (log_take(c, CTRL_LOG_QUEUE))
                LOG(c, PORT_LOG_WARN, "rx: command queue full, command dropped (a=command, b=queued)",
                    m.u.cmd.command, c->n_cmd);
        }
        return CTRL_RX_NONE;
    case PROTO_MSG_IMU_GYRO:
        c->gyro = m.u.vec3;
        c->gyro_seen = 1u;
        return CTRL_RX_NONE;
    case PROTO_MSG_IMU_ACCEL:
        c->accel = m.u.vec3;
        return CTRL_RX_NONE;
    case PROTO_MSG_FOOT:
        c->foot[m.node == PROTO_NODE_FOOT_R ? 0 : 1] = m.u.foot;
        return CTRL_RX_NONE;
    case PROTO_MSG_EMCY:
        if (m.node != PROTO_NODE_CTRL) {
            c->n.emcy_rx = sat_inc(c->n.emcy_rx);
            if (log_take(c, CTRL_LOG_EMCY_RX))
                LOG(c, PORT_LOG_WARN, "rx: EMCY from a node (a=node, b=error code)", m.node,
                    m.u.emcy.error_code);
        }
        return CTRL_RX_NONE;
    case PROTO_MSG_SERVO_CMD:
    case PROTO_MSG_CTRL_STATUS:
    case PROTO_MSG_CTRL_DIAG:
        /* frames only this controller should send: a second controller on the bus */
        c->n.rx_foreign = sat_inc(c->n.rx_foreign);
        if (log_take(c, CTRL_LOG_FOREIGN))
            LOG(c, PORT_LOG_WARN, "rx: frame of another controller ignored (a=id, b=count)", f->id,
                c->n.rx_foreign);
        return CTRL_RX_NONE;
    default: /* NMT, heartbeats: nothing to do for this controller */
        return CTRL_RX_NONE;
    }
}

static int accept(ctrl_t *c, uint8_t command, const char *what, int32_t b)
{
    cmd_result(c, command, PROTO_CMD_ACCEPTED);
    if (log_take(c, CTRL_LOG_CMD_DONE))
        LOG(c, PORT_LOG_INFO, what, command, b);
    return CTRL_OK;
}

static int failed(ctrl_t *c, uint8_t command, int rc)
{
    c->n.commands_failed = sat_inc(c->n.commands_failed);
    cmd_result(c, command, PROTO_CMD_FAILED);
    if (log_take(c, CTRL_LOG_CMD_FAILED))
        LOG(c, PORT_LOG_WARN, "command failed (a=command, b=error code)", command, rc);
    return rc;
}

/* resume of a watchdog hold: every watched servo seen so far answered within the watchdog window,
 * i.e. the watchdog would not trip again on this tick's inputs. 0 and *node = the first stale
 * servo's node otherwise. */
static int servos_fresh(const ctrl_t *c, uint8_t prev, unsigned *node)
{
    unsigned j;
    for (j = 0u; j < PROTO_N_SERVOS; j++) {
        if (!((c->cfg.watch_mask >> j) & 1u) || !c->servo_seen[j] || c->servo[j].counter == prev)
            continue;
        if ((uint32_t)c->stale[j] + 1u >= c->cfg.watchdog_ticks) {
            *node = j + 1u;
            return 0;
        }
    }
    return 1;
}

/* One command against the state (firmware/app/README.md, "Commands"). next: the command queued
 * right after it in the same tick (0 if none): load while learning is the soft start's handover
 * to stored parameters and is accepted only together with the free_run that completes it. */
static int apply_command(ctrl_t *c, uint8_t command, uint8_t arg, uint8_t next)
{
    cpg_status_t st;
    unsigned node = 0u;
    uint8_t prev;
    int rc, idle, held;
    c->n.commands = sat_inc(c->n.commands);
    if (command < PROTO_CMD_LEARN || command > PROTO_CMD_HOLD)
        return refuse(c, command, PROTO_CMD_REFUSED_ARG, "command refused: unknown command (a=command, b=argument)", arg);
    if (command == PROTO_CMD_STORE || command == PROTO_CMD_LOAD ? arg >= PROTO_NV_SLOTS : arg != 0u)
        return refuse(c, command, PROTO_CMD_REFUSED_ARG,
                      "command refused: argument out of range, slot 0..3 for store/load, else 0 (a=command, b=argument)", arg);
    cpg_get_status(&c->cpg, &st);
    idle = st.mode == (uint8_t)CPG_MODE_IDLE;
    held = c->hold != 0u;
    switch (command) {
    case PROTO_CMD_LEARN:
        /* learning passes the teacher through to the servos: from a walk that jumps to a teacher
         * that may not be streamed at all; restarting a learning run loses it */
        if (held)
            return refuse(c, command, PROTO_CMD_REFUSED_STATE, "command refused: learn while held, resume first (a=command, b=CPG mode)", st.mode);
        if (!idle || c->stopping)
            return refuse(c, command, PROTO_CMD_REFUSED_STATE, "command refused: learn only from idle, stop first (a=command, b=CPG mode)", st.mode);
        (void)cpg_learn(&c->cpg); /* valid c: cannot fail */
        hdg_reset(&c->hdg);       /* a new walk: heading and its integral from 0 */
        c->learned = 0u;
        return accept(c, command, "learn: learning, the teacher drives the joints (a=command, b=0)", 0);
    case PROTO_CMD_STOP:
        /* always obeyed: the safe way out of any state */
        if (c->stopping)
            return accept(c, command, "stop: already ramping to the home posture (a=command, b=ticks done)", c->ramp_k);
        if (c->cfg.stop_ramp_ticks == 0u || !c->cpg_active) {
            (void)cpg_stop(&c->cpg); /* no ramp configured, or nothing to ramp from: at home */
            return accept(c, command, "stop: CPG idle, posture kept (a=command, b=0)", 0);
        }
        c->stopping = 1u;
        c->ramp_k = 0u;
        if (held || idle)
            (void)cpg_stop(&c->cpg); /* the gait never restarts: after resume only the ramp runs */
        return accept(c, command, "stop: ramp to the home posture (a=command, b=ramp ticks)", c->cfg.stop_ramp_ticks);
    case PROTO_CMD_FREE_RUN:
        if (held)
            return refuse(c, command, PROTO_CMD_REFUSED_STATE, "command refused: free_run while held, resume first (a=command, b=CPG mode)", st.mode);
        if (c->stopping || (!idle && st.mode != (uint8_t)CPG_MODE_LOCKED))
            return refuse(c, command, PROTO_CMD_REFUSED_STATE,
                          "command refused: free_run only from locked, or from idle with learned parameters (a=command, b=CPG mode)", st.mode);
        if (idle && !c->learned)
            return refuse(c, command, PROTO_CMD_REFUSED_UNLEARNED, "command refused: free_run with nothing learned or loaded (a=command, b=CPG mode)", st.mode);
        rc = cpg_free_run(&c->cpg);
        return rc != CPG_OK ? failed(c, command, rc) : accept(c, command, "free_run: the CPG walks on its own (a=command, b=0)", 0);
    case PROTO_CMD_STORE:
        /* never over a good slot with parameters that were not learned to the end */
        if (!c->learned)
            return refuse(c, command, PROTO_CMD_REFUSED_UNLEARNED, "command refused: store with nothing learned, slot untouched (a=command, b=slot)", arg);
        if (st.mode != (uint8_t)CPG_MODE_LOCKED && st.mode != (uint8_t)CPG_MODE_FREE)
            return refuse(c, command, PROTO_CMD_REFUSED_STATE, "command refused: store only while locked or free, slot untouched (a=command, b=slot)", arg);
        rc = cpg_export(&c->cpg, &c->params);
        if (rc == CPG_OK)
            rc = c->port->nv_write == 0 ? PORT_E_NOSTORE
                 : c->port->nv_write(c->port->user, arg, (const uint8_t *)&c->params, (uint32_t)sizeof c->params);
        return rc != 0 ? failed(c, command, rc) : accept(c, command, "store: learned parameters stored (a=command, b=slot)", arg);
    case PROTO_CMD_LOAD:
        if (held || c->stopping)
            return refuse(c, command, PROTO_CMD_REFUSED_STATE, "command refused: load while held or stopping (a=command, b=CPG mode)", st.mode);
        if (!idle && !(st.mode == (uint8_t)CPG_MODE_LEARNING && next == PROTO_CMD_FREE_RUN))
            return refuse(c, command, PROTO_CMD_REFUSED_STATE,
                          "command refused: load only from idle, or while learning with free_run in the same tick (a=command, b=CPG mode)", st.mode);
        rc = c->port->nv_read == 0 ? PORT_E_NOSTORE
             : c->port->nv_read(c->port->user, arg, (uint8_t *)&c->params, (uint32_t)sizeof c->params);
        if (rc == PORT_OK)
            rc = cpg_import(&c->cpg, &c->params);
        if (rc != 0)
            return failed(c, command, rc);
        c->learned = 1u;
        return accept(c, command, "load: learned parameters loaded, CPG idle (a=command, b=slot)", arg);
    case PROTO_CMD_RESUME:
        if (!held)
            return refuse(c, command, PROTO_CMD_REFUSED_STATE, "command refused: resume with nothing held (a=command, b=CPG mode)", st.mode);
        prev = c->started ? c->counter : 0u;
        if ((c->hold & CTRL_HOLD_DRIVE) && c->drive_bad != 0u) {
            c->recover_due |= c->drive_bad; /* fault reset + enable sequence: the platform's master */
            return refuse(c, command, PROTO_CMD_REFUSED_STALE,
                          "command refused: resume while a drive is lost or in fault, recovery started (a=command, b=drives bits)",
                          (int32_t)c->drive_bad);
        }
        if ((c->hold & CTRL_HOLD_WATCHDOG) && !servos_fresh(c, prev, &node))
            return refuse(c, command, PROTO_CMD_REFUSED_STALE,
                          "command refused: resume while a watched servo is stale, hold kept (a=command, b=node)", (int32_t)node);
        if (c->hold & (CTRL_HOLD_WATCHDOG | CTRL_HOLD_DRIVE))
            emcy_queue(c, 2u, PROTO_EMCY_NO_ERROR, 0u); /* EMCY "error reset" (CiA 301: code 0) */
        c->hold = 0u;
        return accept(c, command, "resume: hold released (a=command, b=tick)", (int32_t)c->n.ticks);
    default: /* PROTO_CMD_HOLD */
        /* a walking biped frozen in mid-step falls: hold is for a robot at rest */
        if (!held && (!idle || c->stopping))
            return refuse(c, command, PROTO_CMD_REFUSED_STATE, "command refused: hold while the gait runs, stop first (a=command, b=CPG mode)", st.mode);
        c->hold = (uint8_t)(c->hold | CTRL_HOLD_COMMAND);
        return accept(c, command, "hold: posture held by command (a=command, b=tick)", (int32_t)c->n.ticks);
    }
}

int ctrl_command(ctrl_t *c, uint8_t command, uint8_t arg)
{
    if (c == 0)
        return CTRL_E_NULL;
    return apply_command(c, command, arg, 0u);
}

/* the watched servos: fresh when they answered the previous SYNC; the watchdog */
static void check_servos(ctrl_t *c, uint8_t prev, uint8_t counter)
{
    unsigned j, first = 0u;
    for (j = 0u; j < PROTO_N_SERVOS; j++) {
        if (!((c->cfg.watch_mask >> j) & 1u) || !c->servo_seen[j])
            continue; /* armed by its first state frame */
        if (c->servo[j].counter == prev) {
            c->stale[j] = 0u;
            if (c->cfg.drive_fault_hold && (c->servo[j].status & PROTO_SERVO_FAULT) && !((c->drive_bad >> j) & 1u))
                ctrl_drive_event(c, (uint8_t)(j + 1u), PROTO_EMCY_DRIVE_FAULT);
            continue;
        }
        c->n.rx_lost = sat_inc(c->n.rx_lost);
        if (c->stale[j] < 0xFFFFu)
            c->stale[j]++;
        if (c->stale[j] >= c->cfg.watchdog_ticks && first == 0u)
            first = j + 1u;
    }
    if (first != 0u && !(c->hold & CTRL_HOLD_WATCHDOG)) {
        c->hold = (uint8_t)(c->hold | CTRL_HOLD_WATCHDOG);
        emcy_queue(c, 3u, PROTO_EMCY_RPDO_TIMEOUT, (uint8_t)first);
        c->n.watchdog_trips = sat_inc(c->n.watchdog_trips);
        LOG(c, PORT_LOG_ERROR, "watchdog: servo state stopped, gait stopped, posture held (a=node, b=sync)",
            first, counter);
    }
}

/* the teacher sample for this tick: every needed bank answered the previous SYNC */
static int teacher_fresh(ctrl_t *c, uint8_t prev)
{
    unsigned b, i, missing = 0u;
    cpg_status_t st;
    for (b = 0u; b < PROTO_TEACH_BANKS; b++)
        if ((((unsigned)c->teach_banks >> b) & 1u) && !(c->teach_valid[b] && c->teach_counter[b] == prev))
            missing++;
    if (missing != 0u) {
        /* a teacher stream that has started and then misses a tick: lost frames */
        cpg_get_status(&c->cpg, &st);
        if (c->teach_ever && st.teacher_needed &&
            (st.mode == CPG_MODE_LEARNING || st.mode == CPG_MODE_LOCKED))
            c->n.rx_lost = sat_add(c->n.rx_lost, missing);
        return 0;
    }
    for (i = 0u; i < c->cfg.n_joints; i++)
        c->teach_q27[i] = fix_from_pos_bus(&c->fx, c->teach[c->cfg.joint[i]]);
    return 1;
}

static int16_t clamp_joint(unsigned j, int16_t v)
{
    if (v < proto_joint_lo(j))
        return proto_joint_lo(j);
    if (v > proto_joint_hi(j))
        return proto_joint_hi(j);
    return v;
}

static uint16_t q27_to_e4(int32_t v) /* Q4.27 -> 1e-4 units, >= 0, saturated */
{
    int64_t r;
    if (v <= 0)
        return 0u;
    r = ((int64_t)v * 10000 + ((int64_t)1 << 26)) >> 27;
    return r > 0xFFFF ? (uint16_t)0xFFFFu : (uint16_t)r;
}

static uint16_t q16_to_e3(int32_t v) /* Q15.16 -> 1e-3 units, >= 0, saturated */
{
    int64_t r;
    if (v <= 0)
        return 0u;
    r = ((int64_t)v * 1000 + ((int64_t)1 << 15)) >> 16;
    return r > 0xFFFF ? (uint16_t)0xFFFFu : (uint16_t)r;
}

/* step 3a, the heading reflex: integrate the yaw rate if it answered the previous SYNC, then
 * turn one foot out on the hip yaw-pitch joints, around the CPG's output or the home posture */
static void heading_reflex(ctrl_t *c, uint8_t prev)
{
    static const uint8_t lj1[2] = {CTRL_JOINT_RLJ1, CTRL_JOINT_LLJ1};
    int32_t u, off[2], base;
    unsigned s, j;
    const int fresh = c->gyro_seen && c->gyro.counter == prev;
    if (c->gyro_seen && !fresh)
        c->n.rx_lost = sat_inc(c->n.rx_lost); /* an input we use that missed its tick */
    (void)hdg_tick(&c->hdg, c->gyro.z, fresh, &u); /* arguments valid: cannot fail */
    if (!fresh) {
        hdg_status_t st;
        hdg_get_status(&c->hdg, &st);
        if (decade(st.stale))
            LOG(c, PORT_LOG_WARN, "heading reflex: no fresh IMU_GYRO, heading held (a=tick, b=stale ticks)",
                c->n.ticks + 1u, st.stale);
    }
    hdg_offsets(u, &off[0], &off[1]);
    for (s = 0u; s < 2u; s++) {
        j = lj1[s];
        base = c->hdg_slot[s] != 0xFFu ? c->out_q27[c->hdg_slot[s]] : fix_from_pos_bus(&c->fx, c->cfg.home[j]);
        c->target[j] = clamp_joint(j, fix_to_pos_bus(&c->fx, fix_add(&c->fx, base, off[s])));
    }
}

/* step 3b: the stop ramp, target = home + (1 - s) (gait target - home), s = smoothstep(k / n);
 * weights in Q15 (|target - home| < 2^16, so the products stay in int32) */
static void stop_ramp(ctrl_t *c)
{
    const uint32_t n = c->cfg.stop_ramp_ticks;
    uint32_t x, s;
    int32_t w, d, p;
    unsigned j;
    c->ramp_k++;
    if (c->ramp_k >= n) {
        for (j = 0u; j < PROTO_N_SERVOS; j++)
            c->target[j] = c->cfg.home[j];
        (void)cpg_stop(&c->cpg);
        c->stopping = 0u;
        c->cpg_active = 0u; /* the posture stays home until learn or free_run */
        c->cmd_diag_due = 1u; /* CTRL_DIAG_CMD says the stop is done */
        LOG(c, PORT_LOG_INFO, "stop: home posture reached, CPG idle (a=tick, b=0)", c->n.ticks + 1u, 0);
        return;
    }
    x = ((uint32_t)c->ramp_k << 15) / n;              /* Q15, 0..1 */
    s = ((x * x) >> 15) * (3u * 32768u - 2u * x) >> 15; /* Q15 smoothstep */
    w = (int32_t)(32768u - s);                         /* Q15 weight of the gait */
    for (j = 0u; j < PROTO_N_SERVOS; j++) {
        d = (int32_t)c->target[j] - (int32_t)c->cfg.home[j];
        p = d * w;
        p = (p >= 0 ? p + 16384 : p - 16384) / 32768; /* to nearest, ties away from 0 */
        c->target[j] = (int16_t)(c->cfg.home[j] + p); /* between home and the target: in limits */
    }
}

uint8_t ctrl_next_counter(const ctrl_t *c)
{
    return proto_sync_next(c == 0 ? 0u : c->counter);
}

int ctrl_tick(ctrl_t *c, uint8_t counter)
{
    proto_msg_t m;
    cpg_status_t st;
    uint8_t prev;
    unsigned i, d, n;
    int mode = 0, have_teach, hb;

    if (c == 0)
        return CTRL_E_NULL;
    if (counter < 1u || counter > PROTO_SYNC_MAX)
        return CTRL_E_CONFIG;
    prev = c->started ? c->counter : 0u;
    if (c->started) {
        d = proto_sync_delta(c->counter, counter);
        if (d > 1u) {
            c->n.rx_lost = sat_add(c->n.rx_lost, d - 1u); /* SYNCs we never saw */
            if (log_take(c, CTRL_LOG_SYNC_JUMP))
                LOG(c, PORT_LOG_WARN, "rx: SYNC counter jumped, ticks lost (a=lost, b=counter)", d - 1u,
                    counter);
        }
    }
    c->n_tx = 0u;

    /* 1. commands, in arrival order, each checked against the state it finds */
    n = c->n_cmd;
    c->n_cmd = 0u;
    for (i = 0u; i < n; i++)
        (void)apply_command(c, c->cmdq[i].command, c->cmdq[i].arg,
                            i + 1u < n ? c->cmdq[i + 1u].command : (uint8_t)0u);

    /* 2. inputs */
    check_servos(c, prev, counter);
    have_teach = teacher_fresh(c, prev);

    /* 3. the CPG, unless the posture is held */
    if (!c->hold) {
        mode = cpg_tick(&c->cpg, have_teach ? c->teach_q27 : (const int32_t *)0, c->out_q27);
        if (mode < 0) {
            LOG(c, PORT_LOG_ERROR, "cpg_tick failed (a=error code, b=sync)", mode, counter);
        } else {
            if (mode != CPG_MODE_IDLE)
                c->cpg_active = 1u;
            if (c->cpg_active)
                for (i = 0u; i < c->cfg.n_joints; i++) {
                    unsigned j = c->cfg.joint[i];
                    c->target[j] = clamp_joint(j, fix_to_pos_bus(&c->fx, c->out_q27[i]));
                }
            /* 3a. the heading reflex (off: nothing at all happens here) */
            if (c->cpg_active && c->hdg_on)
                heading_reflex(c, prev);
            /* 3b. the stop ramp */
            if (c->stopping)
                stop_ramp(c);
        }
    }

    /* 4. outputs: targets for every servo, then the controller's own frames, STATUS last */
    if (!c->started) {
        memset(&m, 0, sizeof m);
        m.kind = PROTO_MSG_NMT;
        m.u.nmt.command = PROTO_NMT_START;
        m.u.nmt.node = 0u; /* all nodes operational */
        tx(c, &m);
    }
    for (i = 0u; i < PROTO_N_SERVOS; i++) {
        memset(&m, 0, sizeof m);
        m.kind = PROTO_MSG_SERVO_CMD;
        m.node = (uint8_t)(PROTO_NODE_SERVO_FIRST + i);
        m.u.servo_cmd.target = clamp_joint(i, c->target[i]);
        m.u.servo_cmd.control = (uint8_t)(PROTO_SERVO_CTL_ENABLE | (c->hold ? PROTO_SERVO_CTL_HOLD : 0u));
        m.u.servo_cmd.counter = counter;
        tx(c, &m);
    }
    if (c->emcy_prio != 0u) {
        memset(&m, 0, sizeof m);
        m.kind = PROTO_MSG_EMCY;
        m.node = PROTO_NODE_CTRL;
        m.u.emcy.error_code = c->emcy_code;
        /* the error register as it stands: generic + communication while the watchdog holds */
        m.u.emcy.error_register = (uint8_t)((c->hold & (CTRL_HOLD_WATCHDOG | CTRL_HOLD_DRIVE)) ? PROTO_EMCY_REG_GENERIC | PROTO_EMCY_REG_COMM : 0u);
        m.u.emcy.info = c->emcy_info;
        m.u.emcy.counter = counter;
        tx(c, &m);
        if (c->emcy_prio == 1u) {
            d = c->cfg.tick_us >= CTRL_EMCY_INHIBIT_US ? 1u : CTRL_EMCY_INHIBIT_US / c->cfg.tick_us;
            c->emcy_answer_next = sat_add(c->n.ticks, d);
        }
        c->emcy_prio = 0u;
    }
    c->n.ticks = sat_inc(c->n.ticks);
    hb = c->cfg.heartbeat_ticks != 0u && (c->n.ticks - 1u) % c->cfg.heartbeat_ticks == 0u;
    if (hb)
        tx_heartbeat(c, PROTO_HB_OPERATIONAL);

    cpg_get_status(&c->cpg, &st);
    if ((st.mode == (uint8_t)CPG_MODE_LOCKED || st.mode == (uint8_t)CPG_MODE_FREE) && !st.teacher_needed)
        c->learned = 1u; /* learning ran to the end: these parameters may be stored */
    if (c->cmd_diag_due || hb) {
        memset(&m, 0, sizeof m);
        m.kind = PROTO_MSG_CTRL_DIAG_CMD;
        m.node = PROTO_NODE_CTRL;
        m.u.diag_cmd.refused_state = sat_u8(c->n.refused[PROTO_CMD_REFUSED_STATE - 1u]);
        m.u.diag_cmd.refused_unlearned = sat_u8(c->n.refused[PROTO_CMD_REFUSED_UNLEARNED - 1u]);
        m.u.diag_cmd.refused_stale = sat_u8(c->n.refused[PROTO_CMD_REFUSED_STALE - 1u]);
        m.u.diag_cmd.refused_arg = sat_u8(c->n.refused[PROTO_CMD_REFUSED_ARG - 1u]);
        m.u.diag_cmd.refused_queue = sat_u8(c->n.refused[PROTO_CMD_REFUSED_QUEUE - 1u]);
        m.u.diag_cmd.failed = sat_u8(c->n.commands_failed);
        m.u.diag_cmd.last_command = c->last_command;
        m.u.diag_cmd.last_result = c->last_result;
        m.u.diag_cmd.learned = c->learned;
        m.u.diag_cmd.stopping = c->stopping;
        m.u.diag_cmd.counter = counter;
        tx(c, &m);
        c->cmd_diag_due = 0u;
    }
    memset(&m, 0, sizeof m);
    m.kind = PROTO_MSG_CTRL_DIAG;
    m.node = PROTO_NODE_CTRL;
    m.u.diag.rx_malformed = sat_u16(c->n.rx_malformed);
    m.u.diag.rx_lost = sat_u16(c->n.rx_lost);
    m.u.diag.rx_duplicate = sat_u16(c->n.rx_duplicate);
    n = (unsigned)sat_add(st.overflow, c->fx.overflow);
    m.u.diag.overflow = (uint8_t)(n > 255u ? 255u : n);
    m.u.diag.counter = counter;
    tx(c, &m);

    memset(&m, 0, sizeof m);
    m.kind = PROTO_MSG_CTRL_STATUS;
    m.node = PROTO_NODE_CTRL;
    m.u.status.mode = (uint8_t)(st.mode & 3u);
    m.u.status.stage = (uint8_t)(st.stage > 5u ? 5u : st.stage);
    m.u.status.teacher_needed = (uint8_t)(st.teacher_needed ? 1u : 0u);
    m.u.status.hold = (uint8_t)(c->hold != 0u ? 1u : 0u);
    m.u.status.omega = q16_to_e3(st.omega_q16);
    m.u.status.k = q27_to_e4(st.k_q27);
    m.u.status.error = q27_to_e4(st.err_q27);
    m.u.status.counter = counter;
    tx(c, &m);

    if (c->cfg.produce_sync) {
        memset(&m, 0, sizeof m);
        m.kind = PROTO_MSG_SYNC;
        m.u.sync.counter = counter;
        tx(c, &m);
    }
    c->counter = counter;
    c->started = 1u;
    if (c->log_quiet != 0u)
        log_flush(c);
    return mode < 0 ? mode : (int)st.mode;
}

void ctrl_drive_event(ctrl_t *c, uint8_t node, uint16_t code)
{
    if (c == 0 || node < PROTO_NODE_SERVO_FIRST || node > PROTO_NODE_SERVO_LAST)
        return;
    c->drive_bad |= 1u << (node - 1u);
    c->hold = (uint8_t)(c->hold | CTRL_HOLD_DRIVE);
    emcy_queue(c, 3u, code, node);
    LOG(c, PORT_LOG_ERROR, code == PROTO_EMCY_HEARTBEAT ? "drive lost (heartbeat): gait stopped, posture held (a=node, b=tick)"
                                                        : "drive in fault: gait stopped, posture held (a=node, b=tick)",
        node, c->n.ticks + 1u);
}

void ctrl_drive_ok(ctrl_t *c, uint8_t node)
{
    if (c == 0 || node < PROTO_NODE_SERVO_FIRST || node > PROTO_NODE_SERVO_LAST)
        return;
    c->drive_bad &= ~(1u << (node - 1u));
    c->recover_due &= ~(1u << (node - 1u));
    LOG(c, PORT_LOG_INFO, "drive recovered: fault reset and enabled again; resume releases the hold (a=node, b=tick)",
        node, c->n.ticks + 1u);
}

void ctrl_retransmit(ctrl_t *c)
{
    unsigned i;
    if (c == 0)
        return;
    for (i = 0u; i < c->n_tx; i++)
        if (c->port->can_tx(c->port->user, &c->tx[i]) != PORT_OK)
            c->n.tx_errors = sat_inc(c->n.tx_errors);
}
