/*
 * The application-level golden run, prefix golden_app_: the whole controller application
 * (firmware/app: CAN frames in, CPG, CAN frames out) replayed on a recorded frame sequence.
 *
 * Recording (host only, golden/app_record.c): the application runs in lockstep against a scripted
 * bus - per tick the teacher's sample frames (CTRL_TEACH), the servo states of the six driven
 * joints (each servo reports the position it was last commanded: a perfect servo), IMU and foot
 * frames, then SYNC; a LEARN command before the first tick, FREE_RUN when the teacher stops (the
 * CPG has locked by then: the command policy accepts free_run only from locked), and a STORE and a
 * HOLD while learning, which the policy refuses (answered by EMCY, counted in CTRL_DIAG_CMD).
 * Every frame it received is written out as a C array (the recorded input), every frame it sent
 * as a trace. Replay (golden/app_runner.c, host and Cortex-M): the recorded frames go through the
 * CAN receive ring (board/cm_can.c, the receive interrupt's side), the main loop hands them to
 * ctrl_on_frame() and runs ctrl_tick() on each SYNC, transmitted frames come out of the transmit
 * ring into the trace. The replay's trace must equal the recording's, on every target.
 *
 * TX trace (little-endian words): "CPGA", version 1, 0, ticks, learn_ticks; then per group (group
 * 0 = ctrl_boot, then one per tick): frame count, and per frame id, len | flags << 8, data[0..3],
 * data[4..7] (byte 0 lowest).
 */
#ifndef GOLDEN_APP_H
#define GOLDEN_APP_H

#include <stdint.h>

#include "ctrl_app.h"

#define GOLDEN_APP_TRACE_MAGIC 0x41475043u /* "CPGA" */

typedef struct {
    uint32_t ticks;               /* SYNCs in the recording */
    uint32_t learn_ticks;         /* ticks with teacher frames */
    const uint16_t *per_tick;     /* frames received before and including each tick's SYNC */
    const uint8_t *stream;        /* frames: id (2 bytes, little-endian), len, data[len] */
    uint32_t stream_len;
} golden_app_frames_t;

extern const golden_app_frames_t golden_app_frames;

/* The application configuration of the golden run (the same for recording and replay):
 * ctrl_default_config() (two-layer CPG on the six pitch joints, lockstep), watching only the
 * six driven servos (the recording carries their states). */
void golden_app_config(ctrl_config_t *cfg);

/* One frame as a trace record. Returns 0 or -1 (write failed). */
int golden_app_put_frame(const proto_frame_t *f);

#endif /* GOLDEN_APP_H */
