/*
 * QEMU smoke test of the board firmware (board/controller_main.c, real-time mode): links the very
 * same main loop, application and board port, and stands in for the CAN peripheral - the
 * cm_can_hw_kick() hook (weak in board/cm_can.c) takes every queued frame off the transmit ring
 * as a bus would. After CM_SMOKE_SYNCS SYNC frames it logs what it saw through semihosting and
 * ends the run: status 0 when the SYNC counters ran 1, 2, 3, ... without a gap, every tick sent
 * its 22 servo targets and CTRL_STATUS before SYNC, and the SysTick time base advanced at the
 * tick rate (within one tick of slack for processing latency).
 *
 * Before that the board's CANopen master boots the drives through the same stand-in: it answers
 * NMT reset communication with the boot-ups of nodes 1..25 and every SDO request of a drive like
 * a CiA 402 drive would (a written value reads back; 0x1000 says CiA 402; the statusword follows
 * the controlword through shutdown, switch on, enable operation). The smoke run therefore also
 * checks that the boot ends in NMT start before the first SYNC (boot_sdo counts its transfers).
 */
#include <stdint.h>

#include "cm_can.h"
#include "cm_timer.h"
#include "golden_trace.h"
#include "proto.h"
#include "semihost.h"

#define CM_SMOKE_SYNCS 25u
#define TICK_US 20000u /* ctrl_default_config's tick */

static uint32_t syncs, servo_cmds, status_frames, bad, boot_sdo, nmt_start;

/* ---- stand-in drives for the boot: per node, the last controlword and the values the master
 * writes and reads back (mode, heartbeat time, PDO communication and mapping: 16 slots) ---- */
#define DRV_SLOTS 16u
static uint32_t drv_val[PROTO_N_SERVOS][DRV_SLOTS];
static uint16_t drv_cw[PROTO_N_SERVOS];

static int drv_slot(uint16_t index, uint8_t sub)
{
    switch (index) {
    case 0x6060u: case 0x6061u: return 0;
    case 0x1017u: return 1;
    case 0x1400u: return sub >= 1u && sub <= 2u ? 1 + (int)sub : -1;      /* 2, 3 */
    case 0x1800u: return sub >= 1u && sub <= 2u ? 3 + (int)sub : -1;      /* 4, 5 */
    case 0x1600u: return sub <= 3u ? 6 + (int)sub : -1;                   /* 6..9 */
    case 0x1A00u: return sub <= 5u ? 10 + (int)sub : -1;                  /* 10..15 */
    default: return -1;
    }
}

static void answer(uint32_t id, uint8_t cmd, uint16_t index, uint8_t sub, uint32_t v)
{
    proto_frame_t r;
    unsigned k;
    r.id = id;
    r.len = 8u;
    r.flags = 0u;
    r.data[0] = cmd;
    r.data[1] = (uint8_t)(index & 0xFFu);
    r.data[2] = (uint8_t)(index >> 8);
    r.data[3] = sub;
    for (k = 0u; k < 4u; k++)
        r.data[4u + k] = (uint8_t)((v >> (8u * k)) & 0xFFu);
    if (cm_can_isr_rx_push(&r) != 0)
        bad++;
}

static uint32_t drv_read(unsigned j, uint16_t index, uint8_t sub)
{
    int s;
    if (index == 0x1000u)
        return 0x00020192u; /* CiA 402 servo drive */
    if (index == 0x1008u)
        return 0x00475043u; /* "CPG": a short name, expedited */
    if (index == 0x6041u) {
        switch (drv_cw[j] & 0x0Fu) {
        case 0x06u: return 0x0231u;
        case 0x07u: return 0x0233u;
        case 0x0Fu: return 0x0237u;
        default: return 0x0250u;
        }
    }
    s = drv_slot(index, sub);
    return s < 0 ? 0u : drv_val[j][s];
}

static void drv_write(unsigned j, uint16_t index, uint8_t sub, uint32_t v)
{
    int s = drv_slot(index, sub);
    if (index == 0x6040u)
        drv_cw[j] = (uint16_t)v;
    if (s >= 0)
        drv_val[j][s] = v;
}

static void boot_stand_in(const proto_msg_t *m, const proto_frame_t *f)
{
    unsigned n;
    if (m->kind == PROTO_MSG_NMT && (m->u.nmt.command == PROTO_NMT_RESET_COMM || m->u.nmt.command == PROTO_NMT_RESET_NODE)) {
        proto_frame_t b;
        b.len = 1u;
        b.flags = 0u;
        b.data[0] = PROTO_HB_BOOTUP;
        for (n = 1u; n <= PROTO_NODE_FOOT_L; n++) {
            b.id = PROTO_FC_HB + n;
            if (cm_can_isr_rx_push(&b) != 0)
                bad++;
        }
    } else if (m->kind == PROTO_MSG_NMT && m->u.nmt.command == PROTO_NMT_START) {
        nmt_start++;
    } else if (m->kind == PROTO_MSG_SDO_REQ) {
        const unsigned j = (unsigned)m->node - 1u;
        const uint16_t index = m->u.sdo.index;
        const uint8_t sub = m->u.sdo.subindex;
        boot_sdo++;
        if ((f->data[0] & 0xE0u) == 0x20u) { /* expedited download */
            drv_write(j, index, sub, m->u.sdo.data);
            answer(PROTO_FC_SDO_TX + m->node, 0x60u, index, sub, 0u);
        } else if ((f->data[0] & 0xE0u) == 0x40u) { /* upload: expedited, 4 bytes */
            answer(PROTO_FC_SDO_TX + m->node, 0x43u, index, sub, drv_read(j, index, sub));
        } else {
            answer(PROTO_FC_SDO_TX + m->node, 0x80u, index, sub, 0x05040001u); /* not a command we serve */
        }
    }
}
static uint8_t last_counter;
static uint64_t first_us, last_us;

/* golden_trace.c's logging goes to the semihosting console */
void golden_io_log(const char *line)
{
    cm_sh_write0(line);
}

int golden_io_write(const void *buf, size_t n)
{
    (void)buf;
    (void)n;
    return 0;
}

void cm_can_hw_kick(void)
{
    proto_frame_t f;
    proto_msg_t m;
    while (cm_can_isr_tx_pop(&f)) {
        if (proto_decode(&f, &m) != PROTO_OK) {
            bad++;
            continue;
        }
        if (m.kind == PROTO_MSG_NMT || m.kind == PROTO_MSG_SDO_REQ) {
            if (syncs != 0u)
                bad++; /* the boot is over before the first SYNC */
            boot_stand_in(&m, &f);
        } else if (m.kind == PROTO_MSG_SERVO_CMD) {
            servo_cmds++;
        } else if (m.kind == PROTO_MSG_CTRL_STATUS) {
            status_frames++;
        } else if (m.kind == PROTO_MSG_SYNC) {
            /* SYNC is the last frame of a tick in real-time mode */
            const uint64_t now = cm_timer_now_us();
            if (syncs == 0u) {
                first_us = now;
            }
            last_us = now;
            if (m.u.sync.counter != proto_sync_next(last_counter)) {
                bad++;
            }
            last_counter = m.u.sync.counter;
            syncs++;
            if (syncs == CM_SMOKE_SYNCS) {
                const uint32_t elapsed = (uint32_t)(last_us - first_us);
                /* SYNC goes out at the end of a tick, some processing after the deadline; under
                 * QEMU the first tick also pays for translating the code, in timer time. So one
                 * tick of slack: the time base must have advanced at least 23 tick lengths. */
                const uint32_t need = (CM_SMOKE_SYNCS - 2u - cm_timer_overruns()) * TICK_US;
                golden_log_kv("syncs", (int32_t)syncs);
                golden_log_kv("servo_cmds", (int32_t)servo_cmds);
                golden_log_kv("status_frames", (int32_t)status_frames);
                golden_log_kv("bad_frames", (int32_t)bad);
                golden_log_kv("boot_sdo", (int32_t)boot_sdo);
                golden_log_kv("timer_elapsed_us", (int32_t)elapsed);
                golden_log_kv("timer_overruns", (int32_t)cm_timer_overruns());
                const int ok = bad == 0u && servo_cmds == syncs * PROTO_N_SERVOS && status_frames == syncs
                               && elapsed >= need && nmt_start >= 1u && boot_sdo > 0u;
                cm_sh_write0(ok ? "controller: ok\n" : "controller: FAILED\n");
                cm_sh_exit(ok ? 0 : 1);
            }
        }
    }
}
