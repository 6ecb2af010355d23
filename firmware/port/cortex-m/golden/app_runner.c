/*
 * Replay of the recorded CAN frames through the whole controller application (app_golden.h).
 * Defines golden_run(), like the CPG-level runner, and links with the same golden_io_*.
 * The loop is the firmware's main loop (board/controller_main.c) with the bus replaced by the
 * recording: frames enter through the receive ring, leave through the transmit ring.
 */
#include <stddef.h>
#include <stdint.h>

#include "app_golden.h"
#include "cm_can.h"
#include "golden_expected.h"
#include "golden_io.h"
#include "golden_runner.h"
#include "golden_trace.h"

static ctrl_t ctrl;
static ctrl_config_t cfg;
static port_t port;
static uint32_t ticks_run;

/* Deterministic time: the tick count (port.h: time decides nothing of a tick's result). */
static uint64_t now_us(void *user)
{
    (void)user;
    return (uint64_t)ticks_run * cfg.tick_us;
}

static int can_tx(void *user, const proto_frame_t *f)
{
    (void)user;
    return cm_can_tx(f) == 0 ? PORT_OK : PORT_E_IO;
}

/* Everything transmitted since the last call, as one trace group. */
static proto_frame_t drained[CM_CAN_TX_SLOTS];

static int drain_tx(void)
{
    proto_frame_t *f = drained;
    uint32_t n = 0u;
    while (n < CM_CAN_TX_SLOTS && cm_can_isr_tx_pop(&f[n])) {
        n++;
    }
    int bad = golden_trace_u32(n);
    for (uint32_t i = 0; i < n; i++) {
        bad |= golden_app_put_frame(&f[i]);
    }
    return bad;
}

int golden_run(void)
{
    const golden_app_frames_t *rec = &golden_app_frames;
    golden_app_config(&cfg);
    port.user = NULL;
    port.now_us = now_us;
    port.can_tx = can_tx;
    port.log = NULL;
    port.nv_write = NULL;
    port.nv_read = NULL;
    cm_can_init(1000000u);
    if (ctrl_init(&ctrl, &cfg, &port) != CTRL_OK) {
        return golden_fail(GOLDEN_E_CONFIG, "ctrl_init refused the configuration");
    }
    golden_trace_start();
    if (golden_io_open() != 0) {
        return golden_fail(GOLDEN_E_IO, "cannot open the trace");
    }
    golden_io_log("golden: application replay of recorded CAN frames\n");
    golden_log_kv("ticks", (int32_t)rec->ticks);
    golden_log_kv("learn_ticks", (int32_t)rec->learn_ticks);
    golden_log_kv("calibration_pairs", (int32_t)GOLDEN_CALIBRATION_PAIRS);
    for (unsigned i = 0; i < GOLDEN_CALIBRATION_PAIRS; i++) {
        golden_io_mark_begin();
        golden_io_mark_end();
    }
    int bad = golden_trace_u32(GOLDEN_APP_TRACE_MAGIC);
    bad |= golden_trace_u32(1u);
    bad |= golden_trace_u32(0u);
    bad |= golden_trace_u32(rec->ticks);
    bad |= golden_trace_u32(rec->learn_ticks);
    ctrl_boot(&ctrl);
    bad |= drain_tx();

    uint32_t pos = 0u, syncs = 0u, rx_dropped = 0u;
    for (uint32_t k = 0; k < rec->ticks && bad == 0; k++) {
        /* the receive interrupt's part: this tick's frames into the ring */
        for (uint32_t i = 0; i < rec->per_tick[k]; i++) {
            proto_frame_t f;
            if (pos + 3u > rec->stream_len) {
                return golden_fail(GOLDEN_E_VECTORS, "recorded frame stream truncated");
            }
            f.id = (uint32_t)rec->stream[pos] | (uint32_t)rec->stream[pos + 1u] << 8;
            f.len = rec->stream[pos + 2u];
            f.flags = 0u;
            pos += 3u;
            if (f.len > 8u || pos + f.len > rec->stream_len) {
                return golden_fail(GOLDEN_E_VECTORS, "recorded frame stream corrupt");
            }
            for (unsigned b = 0; b < 8u; b++) {
                f.data[b] = b < f.len ? rec->stream[pos + b] : 0u;
            }
            if (golden_io_perturb() && k == GOLDEN_PERTURB_TICK && f.len > 0u) {
                f.data[0] ^= 1u; /* one bit of one frame */
            }
            pos += f.len;
            if (cm_can_isr_rx_push(&f) != 0) {
                rx_dropped++;
            }
        }
        /* the main loop's part */
        proto_frame_t f;
        uint8_t counter = 0u;
        while (cm_can_rx(&f)) {
            const int r = ctrl_on_frame(&ctrl, &f, &counter);
            if (r == CTRL_RX_SYNC) {
                golden_io_mark_begin();
                const int rc = ctrl_tick(&ctrl, counter);
                golden_io_mark_end();
                ticks_run++;
                syncs++;
                if (rc < 0) {
                    golden_log_kv("tick", (int32_t)k);
                    return golden_fail(GOLDEN_E_TICK, "ctrl_tick returned an error");
                }
                bad |= drain_tx();
            } else if (r == CTRL_RX_SYNC_DUP) {
                ctrl_retransmit(&ctrl);
                bad |= drain_tx();
            }
        }
    }
    if (bad != 0 || golden_trace_flush() != 0 || golden_io_close() != 0) {
        return golden_fail(GOLDEN_E_IO, "trace write failed");
    }
    cpg_status_t s;
    cpg_get_status(&ctrl.cpg, &s);
    cm_can_stats_t cs;
    cm_can_get_stats(&cs);
    golden_log_kv("syncs", (int32_t)syncs);
    golden_log_kv("rx_dropped", (int32_t)rx_dropped);
    golden_log_kv("rx_malformed", (int32_t)ctrl.n.rx_malformed);
    golden_log_kv("tx_errors", (int32_t)ctrl.n.tx_errors);
    golden_log_kv("tx_frames", (int32_t)cs.tx_frames);
    golden_log_kv("final_mode", (int32_t)s.mode);
    golden_log_kv("final_omega_q16", s.omega_q16);
    golden_log_digest();
    golden_io_report();
    if (golden_expected.valid) {
        const uint64_t d = golden_trace_digest();
        if ((uint32_t)(d >> 32) != golden_expected.digest_hi || (uint32_t)d != golden_expected.digest_lo) {
            return golden_fail(GOLDEN_E_MISMATCH, "results differ from the host run's");
        }
        golden_io_log("golden: matches the host run\n");
    }
    if (syncs != rec->ticks || rx_dropped != 0u) {
        return golden_fail(GOLDEN_E_VECTORS, "not every recorded tick ran");
    }
    golden_io_log("golden: done\n");
    return GOLDEN_OK;
}
