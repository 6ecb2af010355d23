/* proto_codec.c - encode/decode of the cpgwalk CAN frames (see proto.h and cpgwalk.dbc). */
#include "proto.h"

/* ---- little-endian field access (all DBC signals are Intel byte order) ---- */
static uint16_t get_u16(const uint8_t *d, unsigned at)
{
    return (uint16_t)((unsigned)d[at] | ((unsigned)d[at + 1u] << 8));
}

static uint32_t get_u32(const uint8_t *d, unsigned at)
{
    return (uint32_t)get_u16(d, at) | ((uint32_t)get_u16(d, at + 2u) << 16);
}

static void put_u32(uint8_t *d, unsigned at, uint32_t v)
{
    unsigned k;
    for (k = 0u; k < 4u; k++)
        d[at + k] = (uint8_t)((v >> (8u * k)) & 0xFFu);
}

static int16_t get_i16(const uint8_t *d, unsigned at)
{
    uint16_t u = get_u16(d, at);
    /* two's complement without implementation-defined conversion */
    return (u & 0x8000u) ? (int16_t)(-(int32_t)(0xFFFFu - u) - 1) : (int16_t)u;
}

static void put_u16(uint8_t *d, unsigned at, uint16_t v)
{
    d[at] = (uint8_t)(v & 0xFFu);
    d[at + 1u] = (uint8_t)(v >> 8);
}

static void put_i16(uint8_t *d, unsigned at, int16_t v)
{
    put_u16(d, at, (uint16_t)((int32_t)v < 0 ? (uint32_t)(65536 + (int32_t)v) : (uint32_t)v));
}

/* full int16 signals are [-32767, 32767] in the DBC (+-3.2767 rad etc.): -32768 is out of range,
 * which also catches the most common garbage pattern 0x8000 */
#define I16_OK(v) ((v) != INT16_MIN)
#define CNT_OK(c) ((c) <= PROTO_SYNC_MAX)

static int teach_slot_joint(unsigned bank, unsigned slot)
{
    unsigned j = bank * PROTO_TEACH_PER_BANK + slot;
    return j < PROTO_N_SERVOS ? (int)j : -1;
}

static int in_joint_range(unsigned joint, int16_t v)
{
    return v >= proto_joint_lo(joint) && v <= proto_joint_hi(joint);
}

/* expected data length of each kind (the DBC's DLC) */
static const uint8_t proto_len[PROTO_MSG_COUNT] = {
    0u, /* NONE */
    2u, /* NMT */
    1u, /* SYNC */
    8u, /* EMCY */
    1u, /* HEARTBEAT */
    8u, /* SERVO_STATE */
    4u, /* SERVO_CMD */
    7u, /* IMU_GYRO */
    7u, /* IMU_ACCEL */
    8u, /* FOOT */
    8u, /* CTRL_STATUS */
    8u, /* CTRL_DIAG */
    3u, /* CTRL_CMD */
    8u, /* CTRL_TEACH */
    8u, /* CTRL_DIAG_CMD */
    8u, /* SDO_REQ */
    8u, /* SDO_RESP */
};

/* identifier -> kind and node; PROTO_MSG_NONE when the id is not in the protocol */
static uint8_t classify(uint32_t id, uint8_t *node)
{
    unsigned fc = (unsigned)(id & 0x780u), n = (unsigned)(id & 0x7Fu);
    *node = (uint8_t)n;
    if (id > 0x7FFu)
        return PROTO_MSG_NONE;
    if (id == PROTO_FC_NMT)
        return PROTO_MSG_NMT;
    if (id == PROTO_FC_SYNC)
        return PROTO_MSG_SYNC;
    switch (fc) {
    case PROTO_FC_EMCY:
        return proto_node_known(n) ? (uint8_t)PROTO_MSG_EMCY : (uint8_t)PROTO_MSG_NONE;
    case PROTO_FC_HB:
        return proto_node_known(n) ? (uint8_t)PROTO_MSG_HEARTBEAT : (uint8_t)PROTO_MSG_NONE;
    case PROTO_FC_TPDO1:
        if (n >= PROTO_NODE_SERVO_FIRST && n <= PROTO_NODE_SERVO_LAST)
            return PROTO_MSG_SERVO_STATE;
        if (n == PROTO_NODE_IMU)
            return PROTO_MSG_IMU_GYRO;
        if (n == PROTO_NODE_FOOT_R || n == PROTO_NODE_FOOT_L)
            return PROTO_MSG_FOOT;
        if (n == PROTO_NODE_CTRL)
            return PROTO_MSG_CTRL_STATUS;
        return PROTO_MSG_NONE;
    case PROTO_FC_RPDO1:
        if (n >= PROTO_NODE_SERVO_FIRST && n <= PROTO_NODE_SERVO_LAST)
            return PROTO_MSG_SERVO_CMD;
        return n == PROTO_NODE_CTRL ? (uint8_t)PROTO_MSG_CTRL_CMD : (uint8_t)PROTO_MSG_NONE;
    case PROTO_FC_TPDO2:
        if (n == PROTO_NODE_IMU)
            return PROTO_MSG_IMU_ACCEL;
        return n == PROTO_NODE_CTRL ? (uint8_t)PROTO_MSG_CTRL_DIAG : (uint8_t)PROTO_MSG_NONE;
    case PROTO_FC_RPDO2:
        return n == PROTO_NODE_CTRL ? (uint8_t)PROTO_MSG_CTRL_TEACH : (uint8_t)PROTO_MSG_NONE;
    case PROTO_FC_TPDO3:
        return n == PROTO_NODE_CTRL ? (uint8_t)PROTO_MSG_CTRL_DIAG_CMD : (uint8_t)PROTO_MSG_NONE;
    case PROTO_FC_SDO_TX:
        return n >= PROTO_NODE_SERVO_FIRST && n <= PROTO_NODE_SERVO_LAST ? (uint8_t)PROTO_MSG_SDO_RESP : (uint8_t)PROTO_MSG_NONE;
    case PROTO_FC_SDO_RX:
        return n >= PROTO_NODE_SERVO_FIRST && n <= PROTO_NODE_SERVO_LAST ? (uint8_t)PROTO_MSG_SDO_REQ : (uint8_t)PROTO_MSG_NONE;
    default:
        return PROTO_MSG_NONE;
    }
}

int proto_decode(const proto_frame_t *f, proto_msg_t *m)
{
    proto_msg_t r;
    const uint8_t *d;
    uint8_t node = 0u, kind;
    unsigned s;

    if (f == (const proto_frame_t *)0 || m == (proto_msg_t *)0)
        return PROTO_E_NULL;
    if (f->flags & (PROTO_FRAME_EXT | PROTO_FRAME_RTR | PROTO_FRAME_ERR | PROTO_FRAME_FD))
        return PROTO_E_ID;
    kind = classify(f->id, &node);
    if (kind == PROTO_MSG_NONE)
        return PROTO_E_ID;
    if (f->len != proto_len[kind])
        return PROTO_E_LEN;
    d = f->data;
    r.kind = kind;
    r.node = node;
    switch (kind) {
    case PROTO_MSG_NMT:
        r.node = 0u;
        r.u.nmt.command = d[0];
        r.u.nmt.node = d[1];
        if (d[0] < 1u || d[0] > PROTO_NMT_RESET_COMM || d[1] > 127u)
            return PROTO_E_RANGE;
        break;
    case PROTO_MSG_SYNC:
        r.node = 0u;
        r.u.sync.counter = d[0];
        if (d[0] < 1u || d[0] > PROTO_SYNC_MAX)
            return PROTO_E_RANGE;
        break;
    case PROTO_MSG_EMCY:
        r.u.emcy.error_code = get_u16(d, 0u);
        r.u.emcy.error_register = d[2];
        r.u.emcy.info = d[3];
        r.u.emcy.counter = d[4];
        if (!CNT_OK(d[4]))
            return PROTO_E_RANGE;
        break;
    case PROTO_MSG_HEARTBEAT:
        r.u.hb.state = d[0];
        if (d[0] > 127u)
            return PROTO_E_RANGE;
        break;
    case PROTO_MSG_SERVO_STATE:
        r.u.servo_state.position = get_i16(d, 0u);
        r.u.servo_state.velocity = get_i16(d, 2u);
        r.u.servo_state.effort = get_i16(d, 4u);
        r.u.servo_state.status = (uint8_t)(d[6] & PROTO_SERVO_STATUS_MASK);
        r.u.servo_state.counter = d[7];
        if (!I16_OK(r.u.servo_state.position) || !I16_OK(r.u.servo_state.velocity) ||
            !I16_OK(r.u.servo_state.effort) || !CNT_OK(d[7]))
            return PROTO_E_RANGE;
        break;
    case PROTO_MSG_SERVO_CMD:
        r.u.servo_cmd.target = get_i16(d, 0u);
        r.u.servo_cmd.control = (uint8_t)(d[2] & PROTO_SERVO_CTL_MASK);
        r.u.servo_cmd.counter = d[3];
        if (!in_joint_range((unsigned)node - 1u, r.u.servo_cmd.target) || !CNT_OK(d[3]))
            return PROTO_E_RANGE;
        break;
    case PROTO_MSG_IMU_GYRO:
    case PROTO_MSG_IMU_ACCEL:
        r.u.vec3.x = get_i16(d, 0u);
        r.u.vec3.y = get_i16(d, 2u);
        r.u.vec3.z = get_i16(d, 4u);
        r.u.vec3.counter = d[6];
        if (!I16_OK(r.u.vec3.x) || !I16_OK(r.u.vec3.y) || !I16_OK(r.u.vec3.z) || !CNT_OK(d[6]))
            return PROTO_E_RANGE;
        break;
    case PROTO_MSG_FOOT:
        r.u.foot.force_z = get_i16(d, 0u);
        r.u.foot.cop_x = get_i16(d, 2u);
        r.u.foot.cop_y = get_i16(d, 4u);
        r.u.foot.contact = (uint8_t)(d[6] & 0x01u);
        r.u.foot.counter = d[7];
        if (!I16_OK(r.u.foot.force_z) || !I16_OK(r.u.foot.cop_x) || !I16_OK(r.u.foot.cop_y) ||
            !CNT_OK(d[7]))
            return PROTO_E_RANGE;
        break;
    case PROTO_MSG_CTRL_STATUS:
        r.u.status.mode = (uint8_t)(d[0] & 0x07u);
        r.u.status.stage = (uint8_t)((d[0] >> 3) & 0x07u);
        r.u.status.teacher_needed = (uint8_t)((d[0] >> 6) & 0x01u);
        r.u.status.hold = (uint8_t)((d[0] >> 7) & 0x01u);
        r.u.status.omega = get_u16(d, 1u);
        r.u.status.k = get_u16(d, 3u);
        r.u.status.error = get_u16(d, 5u);
        r.u.status.counter = d[7];
        if (r.u.status.mode > 3u || r.u.status.stage > 5u || !CNT_OK(d[7]))
            return PROTO_E_RANGE;
        break;
    case PROTO_MSG_CTRL_DIAG:
        r.u.diag.rx_malformed = get_u16(d, 0u);
        r.u.diag.rx_lost = get_u16(d, 2u);
        r.u.diag.rx_duplicate = get_u16(d, 4u);
        r.u.diag.overflow = d[6];
        r.u.diag.counter = d[7];
        if (!CNT_OK(d[7]))
            return PROTO_E_RANGE;
        break;
    case PROTO_MSG_CTRL_DIAG_CMD:
        r.u.diag_cmd.refused_state = d[0];
        r.u.diag_cmd.refused_unlearned = d[1];
        r.u.diag_cmd.refused_stale = d[2];
        r.u.diag_cmd.refused_arg = d[3];
        r.u.diag_cmd.refused_queue = d[4];
        r.u.diag_cmd.failed = d[5];
        r.u.diag_cmd.last_command = (uint8_t)(d[6] & 0x07u);
        r.u.diag_cmd.last_result = (uint8_t)((d[6] >> 3) & 0x07u);
        r.u.diag_cmd.learned = (uint8_t)((d[6] >> 6) & 0x01u);
        r.u.diag_cmd.stopping = (uint8_t)((d[6] >> 7) & 0x01u);
        r.u.diag_cmd.counter = d[7];
        if (r.u.diag_cmd.last_result > PROTO_CMD_RESULT_MAX || !CNT_OK(d[7]))
            return PROTO_E_RANGE;
        break;
    case PROTO_MSG_CTRL_CMD:
        r.u.cmd.command = d[0];
        r.u.cmd.arg = d[1];
        r.u.cmd.counter = d[2];
        if (d[0] < PROTO_CMD_LEARN || d[0] > PROTO_CMD_HOLD || !CNT_OK(d[2]))
            return PROTO_E_RANGE;
        break;
    case PROTO_MSG_CTRL_TEACH:
        r.u.teach.bank = d[0];
        r.u.teach.counter = d[1];
        if (d[0] >= PROTO_TEACH_BANKS || !CNT_OK(d[1]))
            return PROTO_E_RANGE;
        for (s = 0u; s < PROTO_TEACH_PER_BANK; s++) {
            int j = teach_slot_joint(d[0], s);
            int16_t q = get_i16(d, 2u + 2u * s);
            if (j < 0) {
                r.u.teach.q[s] = 0; /* no signal there in the DBC: ignored like cantools does */
                continue;
            }
            if (!in_joint_range((unsigned)j, q))
                return PROTO_E_RANGE;
            r.u.teach.q[s] = q;
        }
        break;
    case PROTO_MSG_SDO_REQ:
    case PROTO_MSG_SDO_RESP:
        r.u.sdo.command = d[0];
        r.u.sdo.index = get_u16(d, 1u);
        r.u.sdo.subindex = d[3];
        r.u.sdo.data = get_u32(d, 4u);
        break;
    default:
        return PROTO_E_ID;
    }
    *m = r;
    return PROTO_OK;
}

static int node_ok(uint8_t kind, uint8_t node)
{
    switch (kind) {
    case PROTO_MSG_NMT:
    case PROTO_MSG_SYNC:
        return 1;
    case PROTO_MSG_EMCY:
    case PROTO_MSG_HEARTBEAT:
        return proto_node_known(node);
    case PROTO_MSG_SERVO_STATE:
    case PROTO_MSG_SERVO_CMD:
    case PROTO_MSG_SDO_REQ:
    case PROTO_MSG_SDO_RESP:
        return node >= PROTO_NODE_SERVO_FIRST && node <= PROTO_NODE_SERVO_LAST;
    case PROTO_MSG_IMU_GYRO:
    case PROTO_MSG_IMU_ACCEL:
        return node == PROTO_NODE_IMU;
    case PROTO_MSG_FOOT:
        return node == PROTO_NODE_FOOT_R || node == PROTO_NODE_FOOT_L;
    default:
        return node == PROTO_NODE_CTRL;
    }
}

static uint32_t kind_id(uint8_t kind, uint8_t node)
{
    switch (kind) {
    case PROTO_MSG_NMT: return PROTO_FC_NMT;
    case PROTO_MSG_SYNC: return PROTO_FC_SYNC;
    case PROTO_MSG_EMCY: return PROTO_FC_EMCY + node;
    case PROTO_MSG_HEARTBEAT: return PROTO_FC_HB + node;
    case PROTO_MSG_SERVO_STATE:
    case PROTO_MSG_IMU_GYRO:
    case PROTO_MSG_FOOT:
    case PROTO_MSG_CTRL_STATUS: return PROTO_FC_TPDO1 + node;
    case PROTO_MSG_SERVO_CMD:
    case PROTO_MSG_CTRL_CMD: return PROTO_FC_RPDO1 + node;
    case PROTO_MSG_IMU_ACCEL:
    case PROTO_MSG_CTRL_DIAG: return PROTO_FC_TPDO2 + node;
    case PROTO_MSG_CTRL_DIAG_CMD: return PROTO_FC_TPDO3 + node;
    case PROTO_MSG_SDO_REQ: return PROTO_FC_SDO_RX + node;
    case PROTO_MSG_SDO_RESP: return PROTO_FC_SDO_TX + node;
    default: return PROTO_FC_RPDO2 + node; /* CTRL_TEACH */
    }
}

int proto_encode(const proto_msg_t *m, proto_frame_t *f)
{
    proto_frame_t r;
    uint8_t *d = r.data;
    unsigned i, s;

    if (m == (const proto_msg_t *)0 || f == (proto_frame_t *)0)
        return PROTO_E_NULL;
    if (m->kind == PROTO_MSG_NONE || m->kind >= PROTO_MSG_COUNT)
        return PROTO_E_KIND;
    if (!node_ok(m->kind, m->node))
        return PROTO_E_NODE;
    for (i = 0u; i < 8u; i++)
        d[i] = 0u;
    r.id = kind_id(m->kind, m->node);
    r.len = proto_len[m->kind];
    r.flags = 0u;
    switch (m->kind) {
    case PROTO_MSG_NMT:
        if (m->u.nmt.command < 1u || m->u.nmt.command > PROTO_NMT_RESET_COMM || m->u.nmt.node > 127u)
            return PROTO_E_RANGE;
        d[0] = m->u.nmt.command;
        d[1] = m->u.nmt.node;
        break;
    case PROTO_MSG_SYNC:
        if (m->u.sync.counter < 1u || m->u.sync.counter > PROTO_SYNC_MAX)
            return PROTO_E_RANGE;
        d[0] = m->u.sync.counter;
        break;
    case PROTO_MSG_EMCY:
        if (!CNT_OK(m->u.emcy.counter))
            return PROTO_E_RANGE;
        put_u16(d, 0u, m->u.emcy.error_code);
        d[2] = m->u.emcy.error_register;
        d[3] = m->u.emcy.info;
        d[4] = m->u.emcy.counter;
        break;
    case PROTO_MSG_HEARTBEAT:
        if (m->u.hb.state > 127u)
            return PROTO_E_RANGE;
        d[0] = m->u.hb.state;
        break;
    case PROTO_MSG_SERVO_STATE: {
        const proto_servo_state_t *v = &m->u.servo_state;
        if (!I16_OK(v->position) || !I16_OK(v->velocity) || !I16_OK(v->effort) ||
            (v->status & ~PROTO_SERVO_STATUS_MASK) != 0u || !CNT_OK(v->counter))
            return PROTO_E_RANGE;
        put_i16(d, 0u, v->position);
        put_i16(d, 2u, v->velocity);
        put_i16(d, 4u, v->effort);
        d[6] = v->status;
        d[7] = v->counter;
        break;
    }
    case PROTO_MSG_SERVO_CMD: {
        const proto_servo_cmd_t *v = &m->u.servo_cmd;
        if (!in_joint_range((unsigned)m->node - 1u, v->target) ||
            (v->control & ~PROTO_SERVO_CTL_MASK) != 0u || !CNT_OK(v->counter))
            return PROTO_E_RANGE;
        put_i16(d, 0u, v->target);
        d[2] = v->control;
        d[3] = v->counter;
        break;
    }
    case PROTO_MSG_IMU_GYRO:
    case PROTO_MSG_IMU_ACCEL: {
        const proto_vec3_t *v = &m->u.vec3;
        if (!I16_OK(v->x) || !I16_OK(v->y) || !I16_OK(v->z) || !CNT_OK(v->counter))
            return PROTO_E_RANGE;
        put_i16(d, 0u, v->x);
        put_i16(d, 2u, v->y);
        put_i16(d, 4u, v->z);
        d[6] = v->counter;
        break;
    }
    case PROTO_MSG_FOOT: {
        const proto_foot_t *v = &m->u.foot;
        if (!I16_OK(v->force_z) || !I16_OK(v->cop_x) || !I16_OK(v->cop_y) || v->contact > 1u ||
            !CNT_OK(v->counter))
            return PROTO_E_RANGE;
        put_i16(d, 0u, v->force_z);
        put_i16(d, 2u, v->cop_x);
        put_i16(d, 4u, v->cop_y);
        d[6] = v->contact;
        d[7] = v->counter;
        break;
    }
    case PROTO_MSG_CTRL_STATUS: {
        const proto_ctrl_status_t *v = &m->u.status;
        if (v->mode > 3u || v->stage > 5u || v->teacher_needed > 1u || v->hold > 1u ||
            !CNT_OK(v->counter))
            return PROTO_E_RANGE;
        d[0] = (uint8_t)(v->mode | (v->stage << 3) | (v->teacher_needed << 6) | (v->hold << 7));
        put_u16(d, 1u, v->omega);
        put_u16(d, 3u, v->k);
        put_u16(d, 5u, v->error);
        d[7] = v->counter;
        break;
    }
    case PROTO_MSG_CTRL_DIAG: {
        const proto_ctrl_diag_t *v = &m->u.diag;
        if (!CNT_OK(v->counter))
            return PROTO_E_RANGE;
        put_u16(d, 0u, v->rx_malformed);
        put_u16(d, 2u, v->rx_lost);
        put_u16(d, 4u, v->rx_duplicate);
        d[6] = v->overflow;
        d[7] = v->counter;
        break;
    }
    case PROTO_MSG_CTRL_DIAG_CMD: {
        const proto_ctrl_diag_cmd_t *v = &m->u.diag_cmd;
        if (v->last_command > 7u || v->last_result > PROTO_CMD_RESULT_MAX || v->learned > 1u ||
            v->stopping > 1u || !CNT_OK(v->counter))
            return PROTO_E_RANGE;
        d[0] = v->refused_state;
        d[1] = v->refused_unlearned;
        d[2] = v->refused_stale;
        d[3] = v->refused_arg;
        d[4] = v->refused_queue;
        d[5] = v->failed;
        d[6] = (uint8_t)(v->last_command | (v->last_result << 3) | (v->learned << 6) | (v->stopping << 7));
        d[7] = v->counter;
        break;
    }
    case PROTO_MSG_CTRL_CMD: {
        const proto_ctrl_cmd_t *v = &m->u.cmd;
        if (v->command < PROTO_CMD_LEARN || v->command > PROTO_CMD_HOLD || !CNT_OK(v->counter))
            return PROTO_E_RANGE;
        d[0] = v->command;
        d[1] = v->arg;
        d[2] = v->counter;
        break;
    }
    case PROTO_MSG_CTRL_TEACH: {
        const proto_ctrl_teach_t *v = &m->u.teach;
        if (v->bank >= PROTO_TEACH_BANKS || !CNT_OK(v->counter))
            return PROTO_E_RANGE;
        d[0] = v->bank;
        d[1] = v->counter;
        for (s = 0u; s < PROTO_TEACH_PER_BANK; s++) {
            int j = teach_slot_joint(v->bank, s);
            if (j < 0)
                continue; /* no joint in this slot: stays 0 */
            if (!in_joint_range((unsigned)j, v->q[s]))
                return PROTO_E_RANGE;
            put_i16(d, 2u + 2u * s, v->q[s]);
        }
        break;
    }
    case PROTO_MSG_SDO_REQ:
    case PROTO_MSG_SDO_RESP:
        d[0] = m->u.sdo.command;
        put_u16(d, 1u, m->u.sdo.index);
        d[3] = m->u.sdo.subindex;
        put_u32(d, 4u, m->u.sdo.data);
        break;
    default:
        return PROTO_E_KIND;
    }
    *f = r;
    return PROTO_OK;
}

uint8_t proto_sync_next(uint8_t counter)
{
    return (counter >= PROTO_SYNC_MAX || counter == 0u) ? (uint8_t)1u : (uint8_t)(counter + 1u);
}

unsigned proto_sync_delta(uint8_t from, uint8_t to)
{
    unsigned a = from == 0u ? PROTO_SYNC_MAX : from, b = to;
    if (b == 0u || b > PROTO_SYNC_MAX || a > PROTO_SYNC_MAX)
        return 0u;
    return (b + PROTO_SYNC_MAX - a) % PROTO_SYNC_MAX;
}
