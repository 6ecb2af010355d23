/*
 * QEMU smoke test of the board firmware (board/controller_main.c, real-time mode): links the very
 * same main loop, application and board port, and stands in for the CAN peripheral - the
 * cm_can_hw_kick() hook (weak in board/cm_can.c) takes every queued frame off the transmit ring
 * as a bus would. After CM_SMOKE_SYNCS SYNC frames it logs what it saw through semihosting and
 * ends the run: status 0 when the SYNC counters ran 1, 2, 3, ... without a gap, every tick sent
 * its 22 servo targets and CTRL_STATUS before SYNC, and the SysTick time base advanced at the
 * tick rate (within one tick of slack for processing latency).
 */
#include <stdint.h>

#include "cm_can.h"
#include "cm_timer.h"
#include "golden_trace.h"
#include "proto.h"
#include "semihost.h"

#define CM_SMOKE_SYNCS 25u
#define TICK_US 20000u /* ctrl_default_config's tick */

static uint32_t syncs, servo_cmds, status_frames, bad;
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
        if (m.kind == PROTO_MSG_SERVO_CMD) {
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
                golden_log_kv("timer_elapsed_us", (int32_t)elapsed);
                golden_log_kv("timer_overruns", (int32_t)cm_timer_overruns());
                const int ok = bad == 0u && servo_cmds == syncs * PROTO_N_SERVOS && status_frames == syncs
                               && elapsed >= need;
                cm_sh_write0(ok ? "controller: ok\n" : "controller: FAILED\n");
                cm_sh_exit(ok ? 0 : 1);
            }
        }
    }
}
