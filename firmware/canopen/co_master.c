/* co_master.c - the CANopen master of the controller (see co_master.h). */
#include "co_master.h"

#include <string.h>

#include "proto.h"

/* phases */
#define CO_PH_IDLE 0u
#define CO_PH_BOOTUP 1u  /* NMT reset sent, waiting for boot-ups */
#define CO_PH_DRIVES 2u  /* SDO scripts of the drives run */
#define CO_PH_RUN 3u     /* NMT start sent: cyclic operation */
#define CO_PH_FAILED 4u

/* CiA 301 SDO command specifiers */
#define SDO_CCS_DOWNLOAD 0x20u
#define SDO_CCS_UPLOAD 0x40u
#define SDO_CCS_UPLOAD_SEG 0x60u
#define SDO_ABORT 0x80u
#define SDO_SCS_DOWNLOAD 0x60u
#define SDO_SCS_UPLOAD 0x40u
#define SDO_TOGGLE 0x10u
#define SDO_ABORT_TIMEOUT 0x05040000u

/* CiA 402 */
#define CW_SHUTDOWN 0x0006u
#define CW_SWITCH_ON 0x0007u
#define CW_ENABLE 0x000Fu
#define CW_FAULT_RESET 0x0080u
#define SW_MASK 0x006Fu
#define SW_READY 0x0021u
#define SW_SWITCHED_ON 0x0023u
#define SW_ENABLED 0x0027u
#define SW_FAULT 0x0008u
#define DEVTYPE_402 0x0192u
#define MODE_CSP 8u
#define HB_NONE 0xFFu /* no heartbeat seen since the boot */

const uint32_t co_rpdo1_map[CO_RPDO1_ENTRIES] = {0x20010010u, 0x20020008u, 0x20030008u};
const uint32_t co_tpdo1_map[CO_TPDO1_ENTRIES] = {0x21010010u, 0x21020010u, 0x21030010u, 0x21040008u,
                                                 0x21050008u};
const uint32_t co_rpdo1_std_map[CO_STD_ENTRIES] = {0x60400010u, 0x607A0020u}; /* controlword, target */
const uint32_t co_tpdo1_std_map[CO_STD_ENTRIES] = {0x60410010u, 0x60640020u}; /* statusword, position */

/* one step of a drive's bring-up script */
enum { OP_READ, OP_EXPECT, OP_WRITE, OP_POLL, OP_DONE };
enum { V_NONE, V_CONST, V_HB, V_RPDO_OFF, V_RPDO, V_TPDO_OFF, V_TPDO, V_RMAP, V_TMAP, V_RCOUNT, V_TCOUNT };
typedef struct {
    uint8_t op;
    uint16_t index;
    uint8_t sub;
    uint8_t size;   /* bytes written */
    uint8_t vkind;  /* what to write / expect */
    uint32_t v;     /* constant, or the map entry number, or the POLL state */
} co_step_t;

#define ST_DEVICE 0u
#define ST_MODE_CHECK 3u
#define ST_ENABLE 38u
static const co_step_t co_script[] = {
    /* 0 */ {OP_READ, 0x1000u, 0u, 0u, V_NONE, 0u}, /* device type: must be CiA 402 */
    /* 1 */ {OP_READ, 0x1008u, 0u, 0u, V_NONE, 0u}, /* device name (segmented upload) */
    /* 2 */ {OP_WRITE, 0x6060u, 0u, 1u, V_CONST, MODE_CSP},
    /* 3 */ {OP_EXPECT, 0x6061u, 0u, 0u, V_CONST, MODE_CSP},
    /* 4 */ {OP_WRITE, 0x1017u, 0u, 2u, V_HB, 0u},
    /* 5 */ {OP_EXPECT, 0x1017u, 0u, 0u, V_HB, 0u},
    /* 6 */ {OP_WRITE, 0x1400u, 1u, 4u, V_RPDO_OFF, 0u},
    /* 7 */ {OP_WRITE, 0x1600u, 0u, 1u, V_CONST, 0u},
    /* 8 */ {OP_WRITE, 0x1600u, 1u, 4u, V_RMAP, 0u},
    /* 9 */ {OP_WRITE, 0x1600u, 2u, 4u, V_RMAP, 1u},
    /* 10 */ {OP_WRITE, 0x1600u, 3u, 4u, V_RMAP, 2u},
    /* 11 */ {OP_WRITE, 0x1600u, 0u, 1u, V_RCOUNT, 0u},
    /* 12 */ {OP_WRITE, 0x1400u, 2u, 1u, V_CONST, 1u}, /* synchronous, every SYNC */
    /* 13 */ {OP_WRITE, 0x1400u, 1u, 4u, V_RPDO, 0u},
    /* 14 */ {OP_WRITE, 0x1800u, 1u, 4u, V_TPDO_OFF, 0u},
    /* 15 */ {OP_WRITE, 0x1A00u, 0u, 1u, V_CONST, 0u},
    /* 16 */ {OP_WRITE, 0x1A00u, 1u, 4u, V_TMAP, 0u},
    /* 17 */ {OP_WRITE, 0x1A00u, 2u, 4u, V_TMAP, 1u},
    /* 18 */ {OP_WRITE, 0x1A00u, 3u, 4u, V_TMAP, 2u},
    /* 19 */ {OP_WRITE, 0x1A00u, 4u, 4u, V_TMAP, 3u},
    /* 20 */ {OP_WRITE, 0x1A00u, 5u, 4u, V_TMAP, 4u},
    /* 21 */ {OP_WRITE, 0x1A00u, 0u, 1u, V_TCOUNT, 0u},
    /* 22 */ {OP_WRITE, 0x1800u, 2u, 1u, V_CONST, 1u},
    /* 23 */ {OP_WRITE, 0x1800u, 1u, 4u, V_TPDO, 0u},
    /* 24 */ {OP_EXPECT, 0x1600u, 0u, 0u, V_RCOUNT, 0u},
    /* 25 */ {OP_EXPECT, 0x1600u, 1u, 0u, V_RMAP, 0u},
    /* 26 */ {OP_EXPECT, 0x1600u, 2u, 0u, V_RMAP, 1u},
    /* 27 */ {OP_EXPECT, 0x1600u, 3u, 0u, V_RMAP, 2u},
    /* 28 */ {OP_EXPECT, 0x1400u, 1u, 0u, V_RPDO, 0u},
    /* 29 */ {OP_EXPECT, 0x1400u, 2u, 0u, V_CONST, 1u},
    /* 30 */ {OP_EXPECT, 0x1A00u, 0u, 0u, V_TCOUNT, 0u},
    /* 31 */ {OP_EXPECT, 0x1A00u, 1u, 0u, V_TMAP, 0u},
    /* 32 */ {OP_EXPECT, 0x1A00u, 2u, 0u, V_TMAP, 1u},
    /* 33 */ {OP_EXPECT, 0x1A00u, 3u, 0u, V_TMAP, 2u},
    /* 34 */ {OP_EXPECT, 0x1A00u, 4u, 0u, V_TMAP, 3u},
    /* 35 */ {OP_EXPECT, 0x1A00u, 5u, 0u, V_TMAP, 4u},
    /* 36 */ {OP_EXPECT, 0x1800u, 1u, 0u, V_TPDO, 0u},
    /* 37 */ {OP_EXPECT, 0x1800u, 2u, 0u, V_CONST, 1u},
    /* 38 */ {OP_READ, 0x6041u, 0u, 0u, V_NONE, 0u}, /* the enable sequence (ST_ENABLE) */
    /* 39 */ {OP_WRITE, 0x6040u, 0u, 2u, V_CONST, CW_FAULT_RESET}, /* only when in FAULT */
    /* 40 */ {OP_WRITE, 0x6040u, 0u, 2u, V_CONST, CW_SHUTDOWN},
    /* 41 */ {OP_POLL, 0x6041u, 0u, 0u, V_CONST, SW_READY},
    /* 42 */ {OP_WRITE, 0x6040u, 0u, 2u, V_CONST, CW_SWITCH_ON},
    /* 43 */ {OP_POLL, 0x6041u, 0u, 0u, V_CONST, SW_SWITCHED_ON},
    /* 44 */ {OP_WRITE, 0x6040u, 0u, 2u, V_CONST, CW_ENABLE},
    /* 45 */ {OP_POLL, 0x6041u, 0u, 0u, V_CONST, SW_ENABLED},
    /* 46 */ {OP_DONE, 0u, 0u, 0u, V_NONE, 0u},
};
#define N_STEPS ((uint8_t)(sizeof co_script / sizeof co_script[0]))

void co_default_config(co_config_t *cfg)
{
    if (cfg == 0)
        return;
    memset(cfg, 0, sizeof *cfg);
    cfg->boot = CO_BOOT_FULL;
    cfg->sdo_retries = 2u;
    cfg->state_polls = 10u;
    cfg->bootup_retries = 3u;
    cfg->heartbeat_ms = 1000u;      /* the DBC's HB_* cycle time */
    cfg->hb_consumer_ticks = 75u;   /* 1.5 heartbeat periods at 20 ms ticks */
    cfg->sdo_timeout_us = 100000u;  /* CiA 301 leaves it to the master; drives answer in ~1 ms */
    cfg->bootup_timeout_us = 1000000u;
}

void co_default_nodes(co_node_table_t *t)
{
    unsigned j;
    if (t == 0)
        return;
    memset(t, 0, sizeof *t);
    for (j = 0u; j < PROTO_N_SERVOS; j++) {
        t->node[j].node_id = (uint8_t)(PROTO_NODE_SERVO_FIRST + j);
        t->node[j].kind = CO_NODE_DRIVE;
        t->node[j].joint = (uint8_t)j;
        t->node[j].profile = CO_PDO_COMPACT;
        t->node[j].pos_per_e4_q16 = 65536;   /* position unit 1e-4 rad (our drives' EDS) */
    }
    t->node[j].node_id = PROTO_NODE_IMU;
    t->node[j + 1u].node_id = PROTO_NODE_FOOT_R;
    t->node[j + 2u].node_id = PROTO_NODE_FOOT_L;
    for (; j < PROTO_N_SERVOS + 3u; j++) {
        t->node[j].kind = CO_NODE_SENSOR;
        t->node[j].joint = 0xFFu;
    }
    t->n_nodes = (uint8_t)(PROTO_N_SERVOS + 3u);
}

int co_init(co_master_t *m, const co_config_t *cfg, const co_node_table_t *t, const port_t *port)
{
    unsigned i, k;
    if (m == 0 || cfg == 0 || t == 0 || port == 0 || port->can_tx == 0 || port->now_us == 0)
        return CO_E_NULL;
    if (cfg->boot > CO_BOOT_NONE || cfg->sdo_retries > 5u || cfg->state_polls < 1u || cfg->state_polls > 50u ||
        cfg->bootup_retries > 10u || cfg->heartbeat_ms == 0u || cfg->hb_consumer_ticks == 0u ||
        cfg->sdo_timeout_us < 1000u || cfg->sdo_timeout_us > 10000000u || cfg->bootup_timeout_us < 1000u ||
        cfg->bootup_timeout_us > 60000000u)
        return CO_E_CONFIG;
    if (t->n_nodes == 0u || t->n_nodes > CO_MAX_NODES)
        return CO_E_CONFIG;
    for (i = 0u; i < t->n_nodes; i++) {
        const co_node_t *n = &t->node[i];
        if (n->node_id < 1u || n->node_id > 127u || (n->kind != CO_NODE_DRIVE && n->kind != CO_NODE_SENSOR))
            return CO_E_CONFIG;
        if (n->kind == CO_NODE_DRIVE && (n->joint >= PROTO_N_SERVOS || n->node_id != n->joint + 1u))
            return CO_E_CONFIG; /* the bus's PDO ids name the joint by node = joint + 1 (proto.h) */
        if (n->kind == CO_NODE_DRIVE && (n->profile > CO_PDO_STANDARD || n->pos_per_e4_q16 < 1 ||
                                         n->pos_per_e4_q16 > (1 << 30)))
            return CO_E_CONFIG;
        for (k = 0u; k < i; k++)
            if (t->node[k].node_id == n->node_id)
                return CO_E_CONFIG;
    }
    memset(m, 0, sizeof *m);
    m->cfg = *cfg;
    m->table = *t;
    m->port = port;
    return CO_OK;
}

static uint64_t now(const co_master_t *m) { return m->port->now_us(m->port->user); }

static void send(co_master_t *m, const proto_frame_t *f)
{
    m->tx_frames++;
    (void)m->port->can_tx(m->port->user, f);
}

static void nmt(co_master_t *m, uint8_t command)
{
    proto_frame_t f;
    memset(&f, 0, sizeof f);
    f.id = PROTO_FC_NMT;
    f.len = 2u;
    f.data[0] = command;
    f.data[1] = 0u; /* all nodes */
    send(m, &f);
}

static void log_ev(const co_master_t *m, int level, const char *what, int32_t a, int32_t b)
{
    if (m->port->log != 0)
        m->port->log(m->port->user, level, what, a, b);
}

static void fail(co_master_t *m, int err, uint8_t node, uint16_t index, uint8_t sub, uint32_t code)
{
    if (m->phase == CO_PH_FAILED)
        return;
    m->phase = CO_PH_FAILED;
    m->error = err;
    m->err_node = node;
    m->err_index = index;
    m->err_sub = sub;
    m->err_code = code;
    log_ev(m, PORT_LOG_ERROR, "canopen: boot failed (a=node, b=error code)", node, err);
}

static void put32(uint8_t *d, uint32_t v)
{
    unsigned k;
    for (k = 0u; k < 4u; k++)
        d[k] = (uint8_t)((v >> (8u * k)) & 0xFFu);
}

static uint32_t get32(const uint8_t *d)
{
    return (uint32_t)d[0] | ((uint32_t)d[1] << 8) | ((uint32_t)d[2] << 16) | ((uint32_t)d[3] << 24);
}

static int is_std(const co_master_t *m, uint8_t node)
{
    unsigned i;
    for (i = 0u; i < m->table.n_nodes; i++)
        if (m->table.node[i].node_id == node)
            return m->table.node[i].profile == CO_PDO_STANDARD;
    return 0;
}

/* the mapping entries of a node's profile */
static unsigned n_entries(const co_master_t *m, uint8_t node, int rx)
{
    return is_std(m, node) ? CO_STD_ENTRIES : rx ? CO_RPDO1_ENTRIES : CO_TPDO1_ENTRIES;
}

static uint32_t step_value(const co_master_t *m, const co_step_t *s, uint8_t node)
{
    const int std = is_std(m, node);
    switch (s->vkind) {
    case V_RCOUNT: return n_entries(m, node, 1);
    case V_TCOUNT: return n_entries(m, node, 0);
    case V_HB: return m->cfg.heartbeat_ms;
    case V_RPDO_OFF: return 0x80000000u | (PROTO_FC_RPDO1 + node);
    case V_RPDO: return PROTO_FC_RPDO1 + node;
    case V_TPDO_OFF: return 0x80000000u | (PROTO_FC_TPDO1 + node);
    case V_TPDO: return PROTO_FC_TPDO1 + node;
    case V_RMAP: return std ? co_rpdo1_std_map[s->v] : co_rpdo1_map[s->v];
    case V_TMAP: return std ? co_tpdo1_std_map[s->v] : co_tpdo1_map[s->v];
    default: return s->v;
    }
}

static void sdo_send(co_master_t *m, co_drive_t *d)
{
    d->busy = 1u;
    d->tries++;
    d->deadline_us = now(m) + m->cfg.sdo_timeout_us;
    send(m, &d->req);
}

/* the request of drive i's current step (or DONE) */
static void step_start(co_master_t *m, unsigned i)
{
    co_drive_t *d = &m->drive[i];
    const uint8_t node = m->table.node[i].node_id;
    const co_step_t *s;
    uint32_t v;
    if (d->step >= N_STEPS)
        d->step = (uint8_t)(N_STEPS - 1u);
    s = &co_script[d->step];
    /* a mapping entry beyond this profile's count: nothing to write or read */
    while ((s->vkind == V_RMAP && s->v >= n_entries(m, node, 1)) || (s->vkind == V_TMAP && s->v >= n_entries(m, node, 0)))
        s = &co_script[++d->step];
    if (s->op == OP_DONE) {
        d->done = 1u;
        d->busy = 0u;
        return;
    }
    memset(&d->req, 0, sizeof d->req);
    d->req.id = PROTO_FC_SDO_RX + node;
    d->req.len = 8u;
    d->req.data[1] = (uint8_t)(s->index & 0xFFu);
    d->req.data[2] = (uint8_t)(s->index >> 8);
    d->req.data[3] = s->sub;
    if (s->op == OP_WRITE) {
        v = step_value(m, s, node);
        /* expedited download, size indicated: 0x23 (4 bytes), 0x2B (2), 0x2F (1) */
        d->req.data[0] = (uint8_t)(SDO_CCS_DOWNLOAD | ((4u - s->size) << 2) | 0x03u);
        put32(&d->req.data[4], v);
    } else {
        d->req.data[0] = SDO_CCS_UPLOAD;
    }
    d->tries = 0u;
    d->seg_toggle = 0u;
    m->sdo_transfers++;
    sdo_send(m, d);
}

static void step_next(co_master_t *m, unsigned i, uint8_t next)
{
    co_drive_t *d = &m->drive[i];
    d->step = next;
    d->polls = 0u;
    step_start(m, i);
}

/* the next step after `step` for this boot mode */
static uint8_t after(const co_master_t *m, uint8_t step)
{
    if (m->cfg.boot == CO_BOOT_ENABLE) {
        if (step == ST_DEVICE)
            return ST_MODE_CHECK;
        if (step == ST_MODE_CHECK)
            return ST_ENABLE;
    }
    return (uint8_t)(step + 1u);
}

static void all_drives_done(co_master_t *m)
{
    unsigned i;
    for (i = 0u; i < m->table.n_nodes; i++)
        if (m->table.node[i].kind == CO_NODE_DRIVE && !m->drive[i].done)
            return;
    if (m->phase == CO_PH_DRIVES) {
        nmt(m, PROTO_NMT_START);
        m->phase = CO_PH_RUN;
        m->t_done_us = now(m);
        log_ev(m, PORT_LOG_INFO, "canopen: drives configured and enabled, NMT start (a=drives, b=SDO transfers)",
               (int32_t)i, (int32_t)m->sdo_transfers);
    }
}

/* a complete SDO answer for drive i: value (uploads) */
static void step_answered(co_master_t *m, unsigned i, uint32_t value)
{
    co_drive_t *d = &m->drive[i];
    const uint8_t node = m->table.node[i].node_id;
    const co_step_t *s = &co_script[d->step];
    uint32_t want;
    d->busy = 0u;
    switch (s->op) {
    case OP_READ:
        if (s->index == 0x1000u && (value & 0xFFFFu) != DEVTYPE_402) {
            fail(m, CO_E_DEVICE, node, s->index, s->sub, value);
            return;
        }
        if (s->index == 0x6041u) {
            d->status = (uint16_t)value;
            step_next(m, i, (value & SW_FAULT) ? (uint8_t)(d->step + 1u) : (uint8_t)(d->step + 2u));
            return;
        }
        break;
    case OP_EXPECT:
        want = step_value(m, s, node);
        if (value != want) {
            fail(m, CO_E_READBACK, node, s->index, s->sub, value);
            return;
        }
        break;
    case OP_POLL:
        d->status = (uint16_t)value;
        if ((value & SW_MASK) != s->v) {
            if (++d->polls >= m->cfg.state_polls) {
                fail(m, CO_E_STATE, node, s->index, s->sub, value);
                return;
            }
            d->tries = 0u;
            d->req.data[0] = SDO_CCS_UPLOAD;
            sdo_send(m, d); /* read the statusword again */
            return;
        }
        break;
    default:
        break;
    }
    step_next(m, i, after(m, d->step));
    if (d->done)
        all_drives_done(m);
}

static int node_slot(const co_master_t *m, unsigned node)
{
    unsigned i;
    for (i = 0u; i < m->table.n_nodes; i++)
        if (m->table.node[i].node_id == node)
            return (int)i;
    return -1;
}

static void on_sdo(co_master_t *m, unsigned i, const proto_frame_t *f)
{
    co_drive_t *d = &m->drive[i];
    const uint8_t node = m->table.node[i].node_id;
    const co_step_t *s = &co_script[d->step];
    const uint8_t *b = f->data;
    const uint8_t cmd = b[0];
    uint16_t index = (uint16_t)(b[1] | (b[2] << 8));
    unsigned n, k;
    if (!d->busy || f->len != 8u)
        return; /* nothing asked: a stale or foreign answer */
    if (cmd == SDO_ABORT) {
        fail(m, CO_E_ABORT, node, index, b[3], get32(&b[4]));
        return;
    }
    if ((d->req.data[0] & 0xE0u) == SDO_CCS_UPLOAD_SEG) { /* a segment of a segmented upload */
        if ((cmd & 0xE0u) != 0x00u || (cmd & SDO_TOGGLE) != d->seg_toggle) {
            fail(m, CO_E_PROTOCOL, node, s->index, s->sub, cmd);
            return;
        }
        n = 7u - ((cmd >> 1) & 0x07u);
        for (k = 0u; k < n && d->name_len + 1u < sizeof d->name; k++)
            d->name[d->name_len++] = (char)b[1u + k];
        d->name[d->name_len] = '\0';
        if (cmd & 0x01u) { /* last segment */
            step_answered(m, i, 0u);
            return;
        }
        d->seg_toggle ^= SDO_TOGGLE;
        d->req.data[0] = (uint8_t)(SDO_CCS_UPLOAD_SEG | d->seg_toggle);
        memset(&d->req.data[1], 0, 7u);
        d->tries = 0u;
        sdo_send(m, d);
        return;
    }
    if (index != s->index || b[3] != s->sub) {
        /* not this request's multiplexer: a late answer to a request sent again after a timeout
         * (the drive answered both), matched by multiplexer as CiA 301 clients do: ignored */
        m->sdo_stale++;
        return;
    }
    if (s->op == OP_WRITE) {
        if (cmd != SDO_SCS_DOWNLOAD) {
            if ((cmd & 0xE0u) == SDO_SCS_UPLOAD) {
                m->sdo_stale++; /* a late answer to the read of the same object before */
                return;
            }
            fail(m, CO_E_PROTOCOL, node, index, b[3], cmd);
            return;
        }
        step_answered(m, i, 0u);
        return;
    }
    if ((cmd & 0xE0u) != SDO_SCS_UPLOAD) {
        if (cmd == SDO_SCS_DOWNLOAD) {
            m->sdo_stale++; /* a late answer to the write of the same object before */
            return;
        }
        fail(m, CO_E_PROTOCOL, node, index, b[3], cmd);
        return;
    }
    if (cmd & 0x02u) { /* expedited: the value in bytes 4..7 (size bits say how many) */
        uint32_t v = get32(&b[4]);
        n = (cmd & 0x01u) ? 4u - ((cmd >> 2) & 0x03u) : 4u;
        if (n < 4u)
            v &= (1u << (8u * n)) - 1u;
        if (s->index == 0x1008u) { /* a short name comes expedited */
            for (k = 0u; k < n && d->name_len + 1u < sizeof d->name; k++)
                d->name[d->name_len++] = (char)b[4u + k];
            d->name[d->name_len] = '\0';
        }
        step_answered(m, i, v);
        return;
    }
    /* segmented upload initiated: ask for the first segment */
    d->name_len = 0u;
    d->seg_toggle = 0u;
    d->req.data[0] = SDO_CCS_UPLOAD_SEG;
    memset(&d->req.data[1], 0, 7u);
    d->tries = 0u;
    sdo_send(m, d);
}

static void start_drives(co_master_t *m)
{
    unsigned i;
    m->phase = CO_PH_DRIVES;
    for (i = 0u; i < m->table.n_nodes; i++)
        if (m->table.node[i].kind == CO_NODE_DRIVE) {
            m->drive[i].done = 0u;
            m->drive[i].step = ST_DEVICE;
            m->drive[i].polls = 0u;
            step_start(m, i); /* all drives in parallel, one transfer each */
        }
    all_drives_done(m); /* a table of sensors only */
}

int co_start(co_master_t *m)
{
    unsigned i;
    if (m == 0)
        return CO_E_NULL;
    m->t_start_us = now(m);
    for (i = 0u; i < m->table.n_nodes; i++) {
        m->drive[i].booted = 0u;
        m->drive[i].hb_age = 0u;
        m->drive[i].lost = 0u;
        m->drive[i].hb_state = HB_NONE;
    }
    if (m->cfg.boot == CO_BOOT_NONE) {
        nmt(m, PROTO_NMT_START);
        m->phase = CO_PH_RUN;
        m->t_done_us = m->t_start_us;
        return CO_OK;
    }
    nmt(m, PROTO_NMT_RESET_COMM);
    m->phase = CO_PH_BOOTUP;
    m->boot_tries = 1u;
    m->boot_deadline_us = m->t_start_us + m->cfg.bootup_timeout_us;
    return CO_OK;
}

int co_on_frame(co_master_t *m, const proto_frame_t *f)
{
    unsigned fc, node, i;
    int slot;
    if (m == 0 || f == 0 || (f->flags & (PROTO_FRAME_EXT | PROTO_FRAME_RTR | PROTO_FRAME_ERR | PROTO_FRAME_FD)))
        return 0;
    fc = (unsigned)(f->id & 0x780u);
    node = (unsigned)(f->id & 0x7Fu);
    if (f->id > 0x7FFu || (fc != PROTO_FC_SDO_TX && fc != PROTO_FC_HB))
        return 0;
    slot = node_slot(m, node);
    if (slot < 0)
        return 0;
    i = (unsigned)slot;
    if (fc == PROTO_FC_SDO_TX) {
        if (f->len != 8u)
            return 0; /* not an SDO frame: the application counts it as malformed */
        m->rx_frames++;
        if (m->phase == CO_PH_DRIVES || (m->phase == CO_PH_RUN && m->drive[i].busy))
            on_sdo(m, i, f);
        return 1; /* SDO answers are the master's alone */
    }
    if (f->len != 1u || f->data[0] > 127u)
        return 0; /* malformed heartbeat: the application counts it */
    m->rx_frames++;
    if (m->phase == CO_PH_BOOTUP) {
        if (f->data[0] == PROTO_HB_BOOTUP && !m->drive[i].booted) {
            m->drive[i].booted = 1u;
            for (i = 0u; i < m->table.n_nodes; i++)
                if (!m->drive[i].booted)
                    return 1;
            start_drives(m);
        }
        return 1;
    }
    if (m->phase == CO_PH_RUN) {
        m->drive[i].hb_state = f->data[0];
        m->drive[i].hb_age = 0u;
    }
    return 0; /* heartbeats: the application may look too */
}

static uint8_t first_missing(const co_master_t *m)
{
    unsigned i;
    for (i = 0u; i < m->table.n_nodes; i++)
        if (!m->drive[i].booted)
            return m->table.node[i].node_id;
    return 0u;
}

void co_poll(co_master_t *m)
{
    unsigned i;
    uint64_t t;
    if (m == 0 || m->phase == CO_PH_FAILED || m->phase == CO_PH_IDLE)
        return;
    t = now(m);
    if (m->phase == CO_PH_BOOTUP && t >= m->boot_deadline_us) {
        if (m->boot_tries > m->cfg.bootup_retries) {
            fail(m, CO_E_BOOTUP, first_missing(m), 0u, 0u, 0u);
            return;
        }
        log_ev(m, PORT_LOG_WARN, "canopen: boot-up missing, NMT reset again (a=node, b=try)", first_missing(m),
               m->boot_tries + 1u);
        m->boot_tries++;
        for (i = 0u; i < m->table.n_nodes; i++)
            m->drive[i].booted = 0u;
        nmt(m, PROTO_NMT_RESET_COMM);
        m->boot_deadline_us = t + m->cfg.bootup_timeout_us;
        return;
    }
    for (i = 0u; i < m->table.n_nodes; i++) {
        co_drive_t *d = &m->drive[i];
        if (!d->busy || t < d->deadline_us)
            continue;
        m->sdo_timeouts++;
        if (d->tries > m->cfg.sdo_retries) {
            /* CiA 301: the client aborts a transfer it gives up */
            proto_frame_t a = d->req;
            a.data[0] = SDO_ABORT;
            put32(&a.data[4], SDO_ABORT_TIMEOUT);
            send(m, &a);
            d->busy = 0u;
            fail(m, CO_E_TIMEOUT, m->table.node[i].node_id, co_script[d->step].index, co_script[d->step].sub, 0u);
            return;
        }
        sdo_send(m, d);
    }
}

int co_result(const co_master_t *m) { return m == 0 ? CO_E_NULL : m->error; }

int co_boot_done(const co_master_t *m) { return m != 0 && m->phase == CO_PH_RUN; }

uint64_t co_next_deadline_us(const co_master_t *m)
{
    uint64_t t = UINT64_MAX;
    unsigned i;
    if (m == 0 || m->phase == CO_PH_FAILED)
        return t;
    if (m->phase == CO_PH_BOOTUP)
        t = m->boot_deadline_us;
    for (i = 0u; i < m->table.n_nodes; i++)
        if (m->drive[i].busy && m->drive[i].deadline_us < t)
            t = m->drive[i].deadline_us;
    return t;
}

int co_tick(co_master_t *m, uint8_t *node)
{
    unsigned i;
    if (m == 0 || node == 0 || m->phase != CO_PH_RUN)
        return CO_EV_NONE;
    for (i = 0u; i < m->table.n_nodes; i++) {
        co_drive_t *d = &m->drive[i];
        if (m->table.node[i].kind != CO_NODE_DRIVE)
            continue;
        if (d->hb_age < 0xFFFFu)
            d->hb_age++;
        if (d->lost || d->busy)
            continue;
        /* a boot-up (the drive reset) or a heartbeat other than operational, or none */
        /* armed at NMT start for the drives this master booted; for drives it found running
         * (CO_BOOT_NONE) by their first heartbeat, as CiA 301's consumer */
        if (m->cfg.boot == CO_BOOT_NONE && d->hb_state == HB_NONE)
            continue;
        if (d->hb_age > m->cfg.hb_consumer_ticks || (d->hb_state != HB_NONE && d->hb_state != PROTO_HB_OPERATIONAL)) {
            d->lost = 1u;
            *node = m->table.node[i].node_id;
            log_ev(m, PORT_LOG_ERROR, "canopen: drive lost (a=node, b=ticks since its heartbeat)", *node, d->hb_age);
            return CO_EV_LOST;
        }
    }
    return CO_EV_NONE;
}

int co_recover(co_master_t *m, uint8_t node)
{
    int slot;
    if (m == 0)
        return CO_E_NULL;
    slot = node_slot(m, node);
    if (m->phase != CO_PH_RUN || slot < 0 || m->table.node[slot].kind != CO_NODE_DRIVE || m->drive[slot].busy)
        return CO_E_CONFIG;
    m->drive[slot].done = 0u;
    m->drive[slot].lost = 0u;
    m->drive[slot].hb_age = 0u;
    m->drive[slot].hb_state = HB_NONE;
    m->drive[slot].step = ST_ENABLE;
    m->drive[slot].polls = 0u;
    step_start(m, (unsigned)slot);
    return CO_OK;
}

int co_busy(const co_master_t *m)
{
    unsigned i;
    if (m == 0)
        return 0;
    for (i = 0u; i < m->table.n_nodes; i++)
        if (m->drive[i].busy)
            return 1;
    return 0;
}

int co_drive_ready(const co_master_t *m, uint8_t node)
{
    int slot = m == 0 ? -1 : node_slot(m, node);
    return slot >= 0 && m->drive[slot].done && !m->drive[slot].busy;
}

/* ---- the standard profile on the wire: the application speaks the DBC's compact frames ---- */
static int std_slot(const co_master_t *m, uint32_t id, uint32_t fc)
{
    int slot;
    if (m == 0 || (id & 0x780u) != fc || m->phase != CO_PH_RUN)
        return -1;
    slot = node_slot(m, id & 0x7Fu);
    if (slot < 0 || m->table.node[slot].kind != CO_NODE_DRIVE || m->table.node[slot].profile != CO_PDO_STANDARD)
        return -1;
    return slot;
}

int co_pdo_to_wire(const co_master_t *m, const proto_frame_t *in, proto_frame_t *out)
{
    int slot;
    int32_t e4;
    int64_t pos;
    uint16_t cw;
    if (in == 0 || out == 0 || in->len != 4u || in->flags != 0u)
        return 0;
    slot = std_slot(m, in->id, PROTO_FC_RPDO1);
    if (slot < 0)
        return 0;
    /* SERVO_CMD: target s16 1e-4 rad, control bits enable/hold/fault_reset, counter */
    e4 = (int32_t)(int16_t)(uint16_t)((unsigned)in->data[0] | ((unsigned)in->data[1] << 8));
    cw = (in->data[2] & PROTO_SERVO_CTL_ENABLE) ? CW_ENABLE : CW_SWITCH_ON;
    if (in->data[2] & PROTO_SERVO_CTL_HOLD)
        cw = (uint16_t)(cw | 0x0100u); /* halt */
    if (in->data[2] & PROTO_SERVO_CTL_FAULT_RESET)
        cw = (uint16_t)(cw | CW_FAULT_RESET);
    pos = ((int64_t)e4 * m->table.node[slot].pos_per_e4_q16 + ((int64_t)1 << 15)) >> 16;
    memset(out, 0, sizeof *out);
    out->id = in->id;
    out->len = 6u;
    out->data[0] = (uint8_t)(cw & 0xFFu);
    out->data[1] = (uint8_t)(cw >> 8);
    put32(&out->data[2], (uint32_t)(int32_t)pos);
    return 1;
}

int co_pdo_from_wire(const co_master_t *m, const proto_frame_t *in, uint8_t counter, proto_frame_t *out)
{
    int slot;
    uint16_t sw;
    int32_t pos;
    int64_t e4;
    uint8_t bits = 0u;
    if (in == 0 || out == 0 || in->len != 6u || in->flags != 0u)
        return 0;
    slot = std_slot(m, in->id, PROTO_FC_TPDO1);
    if (slot < 0)
        return 0;
    sw = (uint16_t)(in->data[0] | (in->data[1] << 8));
    pos = (int32_t)get32(&in->data[2]);
    /* position units -> 1e-4 rad, to nearest: one integer division per frame (no floating point) */
    {
        const int64_t num = (int64_t)pos * 65536, f = m->table.node[slot].pos_per_e4_q16;
        e4 = (num >= 0 ? num + f / 2 : num - f / 2) / f;
    }
    if (e4 > 32767)
        e4 = 32767;
    if (e4 < -32767)
        e4 = -32767;
    if ((sw & SW_MASK) == SW_ENABLED)
        bits |= PROTO_SERVO_ENABLED;
    if (sw & SW_FAULT)
        bits |= PROTO_SERVO_FAULT;
    if (sw & 0x0400u)
        bits |= PROTO_SERVO_TARGET_REACHED;
    if (sw & 0x0800u)
        bits |= PROTO_SERVO_LIMIT_ACTIVE;
    memset(out, 0, sizeof *out);
    out->id = in->id;
    out->len = 8u;
    out->data[0] = (uint8_t)((uint16_t)(int16_t)e4 & 0xFFu);
    out->data[1] = (uint8_t)((uint16_t)(int16_t)e4 >> 8);
    /* velocity and effort are not in the standard mapping: 0 (SDO-readable: 0x606C, 0x6077) */
    out->data[6] = bits;
    out->data[7] = counter; /* no SYNC echo on the wire: the SYNC it answers is the last one sent */
    return 1;
}

/* ---- co_status: one line without stdio ---- */
static unsigned put_s(char *buf, unsigned at, unsigned n, const char *s)
{
    while (*s != '\0' && at + 1u < n)
        buf[at++] = *s++;
    buf[at] = '\0';
    return at;
}

static unsigned put_u(char *buf, unsigned at, unsigned n, uint32_t v, unsigned base, unsigned width)
{
    char tmp[12];
    unsigned k = 0u;
    do {
        uint32_t dg = v % base;
        tmp[k++] = (char)(dg < 10u ? '0' + dg : 'A' + dg - 10u);
        v /= base;
    } while (v != 0u && k < sizeof tmp);
    while (k < width && k < sizeof tmp)
        tmp[k++] = '0';
    while (k > 0u && at + 1u < n)
        buf[at++] = tmp[--k];
    buf[at] = '\0';
    return at;
}

void co_status(const co_master_t *m, char *buf, unsigned n)
{
    unsigned at = 0u;
    const char *what;
    if (buf == 0 || n == 0u)
        return;
    buf[0] = '\0';
    if (m == 0)
        return;
    switch (m->error) {
    case CO_OK: (void)put_s(buf, 0u, n, co_boot_done(m) ? "ok: drives enabled, NMT started" : "boot running"); return;
    case CO_E_BOOTUP: what = "no boot-up after NMT reset communication"; break;
    case CO_E_TIMEOUT: what = "no SDO answer"; break;
    case CO_E_ABORT: what = "SDO abort"; break;
    case CO_E_READBACK: what = "read back a different value"; break;
    case CO_E_STATE: what = "CiA 402 state not reached, statusword"; break;
    case CO_E_DEVICE: what = "not a CiA 402 drive, device type"; break;
    case CO_E_PROTOCOL: what = "SDO answer does not fit the request, command"; break;
    default: what = "error"; break;
    }
    at = put_s(buf, at, n, "node ");
    at = put_u(buf, at, n, m->err_node, 10u, 1u);
    {
        int slot = node_slot(m, m->err_node);
        if (slot >= 0 && m->table.node[slot].kind == CO_NODE_DRIVE && proto_joint_name(m->table.node[slot].joint) != 0) {
            at = put_s(buf, at, n, " (");
            at = put_s(buf, at, n, proto_joint_name(m->table.node[slot].joint));
            at = put_s(buf, at, n, ")");
        }
    }
    at = put_s(buf, at, n, ": ");
    at = put_s(buf, at, n, what);
    if (m->error == CO_E_BOOTUP) {
        at = put_s(buf, at, n, " within ");
        at = put_u(buf, at, n, (uint32_t)(m->cfg.bootup_timeout_us / 1000u) * (uint32_t)(m->cfg.bootup_retries + 1u), 10u, 1u);
        (void)put_s(buf, at, n, " ms");
        return;
    }
    if (m->error == CO_E_ABORT || m->error == CO_E_READBACK || m->error == CO_E_STATE || m->error == CO_E_DEVICE ||
        m->error == CO_E_PROTOCOL) {
        at = put_s(buf, at, n, " 0x");
        at = put_u(buf, at, n, m->err_code, 16u, m->error == CO_E_ABORT ? 8u : 1u);
    }
    if (m->error == CO_E_TIMEOUT) {
        at = put_s(buf, at, n, " within ");
        at = put_u(buf, at, n, (m->cfg.sdo_timeout_us / 1000u) * (uint32_t)(m->cfg.sdo_retries + 1u), 10u, 1u);
        at = put_s(buf, at, n, " ms");
    }
    at = put_s(buf, at, n, " at object 0x");
    at = put_u(buf, at, n, m->err_index, 16u, 4u);
    at = put_s(buf, at, n, ":");
    (void)put_u(buf, at, n, m->err_sub, 16u, 2u);
}
