/*
 * ctrl_app.h - the cpgwalk controller application: one CPG (firmware/core) on the CAN bus
 * (firmware/proto), talking to the world only through port.h.
 *
 * The platform's main loop hands every received frame to ctrl_on_frame() (it latches inputs and
 * counts bad frames) and calls ctrl_tick() once per SYNC: when it receives one (lockstep, the
 * simulator side produces SYNC) or at its own deadline (real time, the controller produces SYNC;
 * then ctrl_tick() also transmits it). See firmware/proto/README.md for the frame flow.
 *
 * Tick k (SYNC counter k, previous tick's counter p; p = 0 before the first tick):
 *   1. pending commands (CTRL_CMD) are checked against the state and applied in arrival order
 *      (the policy: firmware/app/README.md); a refused or failed one is counted per reason,
 *      reported in CTRL_DIAG_CMD and answered with EMCY 0xFF00 | reason;
 *   2. inputs are fresh when they echo p (they answer the previous SYNC): the servo states of the
 *      watched servos, and every teacher bank the CPG's joints need. A watched servo that was seen
 *      once and is not fresh for `watchdog_ticks` ticks trips the watchdog: the gait stops (the CPG
 *      is not ticked), the last posture is held (same targets, hold bit set), EMCY 0x8250 is sent,
 *      and only CTRL_CMD resume releases it, once every watched servo is fresh again;
 *   3. cpg_tick() with the teacher sample (or none), outputs clamped to the joint limits;
 *   3a. the heading reflex (hdg.h; only with cfg.hdg set, and only while the CPG is active and
 *      the posture is not held): the latched IMU_GYRO z rate is integrated when it is fresh (its
 *      counter echoes p, as above; a stale one is not integrated), and the output u turns one
 *      foot out: target[rlj1] = base - max(u, 0), target[llj1] = base - max(-u, 0), clamped to
 *      the joint limits, where base is the CPG's output for that joint if the CPG drives it, else
 *      home. Held, it is frozen (no integration, lj1 targets as they were). Its state is reset at
 *      init and by CTRL_CMD learn (the heading is "since the walk started");
 *   3b. during a stop (CTRL_CMD stop, `stop_ramp_ticks` > 0) every target is blended from the
 *      gait's to the home posture, smoothstep over stop_ramp_ticks unheld ticks; then the CPG is
 *      stopped and the posture is home;
 *   4. SERVO_CMD to all 22 servos, [EMCY], [heartbeat], [CTRL_DIAG_CMD: in a tick that handled a
 *      command, and with the heartbeat], CTRL_DIAG, CTRL_STATUS (always the last frame of a tick),
 *      [SYNC k when the controller is the SYNC producer].
 * Log lines of events that frames cause (malformed or foreign frames, EMCY received, commands,
 * the queue overflowing, SYNC jumps): the first at once, then at most one line a second (ticks)
 * per kind, saying how many were not shown.
 * Deterministic: the same frames in the same order give the same transmitted frames.
 *
 * Q formats: CPG values are Q4.27 rad (fix.h); bus values are int16 1e-4 rad (proto.h).
 */
#ifndef CTRL_APP_H
#define CTRL_APP_H

#include <stdint.h>
#include "cpg.h"
#include "hdg.h"
#include "port.h"
#include "proto.h"

#ifdef __cplusplus
extern "C" {
#endif

#define CTRL_OK 0
#define CTRL_E_NULL (-1)
#define CTRL_E_CONFIG (-2) /* bad ctrl_config_t field (also a cfg.hdg value hdg_init refuses) */
#define CTRL_E_CPG (-3)    /* cpg_init refused the derived configuration */
#define CTRL_E_REFUSED (-4) /* ctrl_command: the command is not allowed in this state */

#define CTRL_CMD_QUEUE 8u
/* canonical indices of the joints the heading reflex turns: the hip yaw-pitch joints */
#define CTRL_JOINT_RLJ1 10u
#define CTRL_JOINT_LLJ1 16u
/* frames of one tick: 22 servo targets, heartbeat, EMCY, NMT, command diag, diag, status, SYNC */
#define CTRL_TX_MAX (PROTO_N_SERVOS + 7u)
/* reasons a command is refused: PROTO_CMD_REFUSED_STATE .. _QUEUE (1..5) */
#define CTRL_N_REFUSE 5u
/* kinds of rate-limited log lines */
#define CTRL_LOG_MALFORMED 0u
#define CTRL_LOG_FOREIGN 1u
#define CTRL_LOG_EMCY_RX 2u
#define CTRL_LOG_QUEUE 3u
#define CTRL_LOG_SYNC_JUMP 4u
#define CTRL_LOG_CMD_DONE 5u
#define CTRL_LOG_CMD_REFUSED 6u
#define CTRL_LOG_CMD_FAILED 7u
#define CTRL_N_LOG 8u
/* ctrl_t.hold bits: why the posture is held */
#define CTRL_HOLD_WATCHDOG 0x01u
#define CTRL_HOLD_COMMAND 0x02u
#define CTRL_HOLD_DRIVE 0x04u   /* a drive lost (CANopen heartbeat) or in FAULT (co_master.h) */
/* EMCY inhibit time of the command answers (CiA 301 object 0x1015): at most one per 100 ms */
#define CTRL_EMCY_INHIBIT_US 100000u

/* ctrl_on_frame() results */
#define CTRL_RX_NONE 0      /* latched or ignored */
#define CTRL_RX_SYNC 1      /* a new SYNC: call ctrl_tick(c, counter) (lockstep) */
#define CTRL_RX_SYNC_DUP 2  /* the last tick's SYNC again: call ctrl_retransmit() (lockstep) */
#define CTRL_RX_MALFORMED 3 /* counted and ignored */

/* The heading reflex (hdg.h, reference teachers/heading.py). All 0 (the default) = off: then the
 * application behaves exactly as without it. Off too when both gains are 0, or u_max is 0. */
typedef struct {
    int32_t gain_q24;   /* rad of toe-out per rad of heading, 0..64 (Q7.24) */
    int32_t gain_i_q24; /* rad of toe-out per rad s of integrated heading, 0..64 (Q7.24) */
    int32_t u_max_q27;  /* the largest toe-out, 0..0.5 rad (Q4.27) */
} ctrl_hdg_config_t;

typedef struct {
    uint8_t layout;                 /* cpg_layout_t */
    uint8_t n_joints;               /* joints the CPG drives, 1..min(CPG_MAX_JOINTS, 22) */
    uint8_t joint[PROTO_N_SERVOS];  /* canonical joint index 0..21 of CPG joint i, distinct */
    uint8_t rhythm_joint;           /* two-layer: CPG joint whose teacher forces the rhythm */
    uint8_t produce_sync;           /* 1: ctrl_tick() transmits SYNC (real-time mode) */
    uint32_t tick_us;               /* 1000..100000, a multiple of 1000 (1 ms oscillator steps) */
    uint32_t watch_mask;            /* bit j: watch the state of servo j (canonical index) */
    uint16_t watchdog_ticks;        /* 1..1000 */
    uint16_t heartbeat_ticks;       /* controller heartbeat period in ticks, 0 = none */
    uint16_t stop_ramp_ticks;       /* CTRL_CMD stop: ticks to blend to home, 0..1000; 0 = stop
                                       where it is (the CPG's outputs hold) */
    int16_t home[PROTO_N_SERVOS];   /* posture before the CPG runs and for joints it does not
                                       drive, 1e-4 rad, inside the limits */
    ctrl_hdg_config_t hdg;          /* heading reflex, off by default (all 0) */
    uint8_t drive_fault_hold;       /* 1: a watched servo whose state says fault holds the posture
                                       (CTRL_HOLD_DRIVE, EMCY 0xFF20); default 0 */
} ctrl_config_t;

typedef struct {
    uint32_t rx_frames, rx_malformed, rx_lost, rx_duplicate, rx_foreign;
    uint32_t tx_errors, ticks, watchdog_trips, emcy_rx;
    uint32_t commands;                /* commands handled: accepted, refused or failed */
    uint32_t commands_failed;         /* accepted, but store/load/import failed */
    uint32_t refused[CTRL_N_REFUSE];  /* per reason PROTO_CMD_REFUSED_* (index reason - 1) */
} ctrl_counters_t;

/* one kind of rate-limited log line */
typedef struct {
    uint32_t next;   /* tick from which the next line may be printed */
    uint32_t quiet;  /* events since the last line, not shown */
    uint32_t total;  /* events of this kind */
} ctrl_ratelog_t;

typedef struct {
    ctrl_config_t cfg;
    const port_t *port;
    cpg_t cpg;
    cpg_params_t params;            /* scratch for store/load */
    fix_ctx_t fx;                   /* the application's own conversions (overflow counted) */
    hdg_t hdg;                      /* the heading reflex (used when hdg_on) */
    uint8_t hdg_on;                 /* cfg.hdg can give a nonzero output */
    uint8_t hdg_slot[2];            /* CPG joint index driving rlj1 / llj1, 0xFF: held at home */
    uint8_t gyro_seen;              /* an IMU_GYRO frame has been latched */
    uint8_t started;                /* a tick has run */
    uint8_t counter;                /* SYNC counter of the last tick, 0 before the first */
    uint8_t hold;                   /* posture held: CTRL_HOLD_* bits (0 = not held) */
    uint8_t cpg_active;             /* the CPG's outputs drive its joints (it left IDLE since
                                       boot or the last completed stop ramp) */
    uint8_t learned;                /* valid learned parameters: learning completed (teacher no
                                       longer needed) or loaded; cleared by learn */
    uint8_t stopping;               /* the stop ramp runs */
    uint16_t ramp_k;                /* unheld ticks of the stop ramp done */
    uint8_t teach_banks;            /* bit b: bank b holds a CPG joint */
    uint8_t teach_ever;             /* a teacher frame has been seen */
    /* latched inputs */
    proto_servo_state_t servo[PROTO_N_SERVOS];
    uint8_t servo_seen[PROTO_N_SERVOS];
    uint16_t stale[PROTO_N_SERVOS];
    int16_t teach[PROTO_N_SERVOS];
    uint8_t teach_counter[PROTO_TEACH_BANKS];
    uint8_t teach_valid[PROTO_TEACH_BANKS];
    proto_vec3_t gyro, accel;
    proto_foot_t foot[2];
    proto_ctrl_cmd_t cmdq[CTRL_CMD_QUEUE];
    uint8_t n_cmd;
    /* outputs */
    int16_t target[PROTO_N_SERVOS]; /* last commanded posture, 1e-4 rad */
    int32_t teach_q27[CPG_MAX_JOINTS];
    int32_t out_q27[CPG_MAX_JOINTS];
    proto_frame_t tx[CTRL_TX_MAX];  /* the last tick's frames (for ctrl_retransmit) */
    uint8_t n_tx;
    uint8_t emcy_prio;              /* EMCY queued for this tick's frames: 0 none, 1 command
                                       answer, 2 error reset, 3 watchdog trip (higher wins) */
    uint8_t emcy_info;
    uint16_t emcy_code;
    uint32_t emcy_answer_next;      /* tick from which the next command answer may go out */
    uint8_t last_command, last_result; /* CTRL_DIAG_CMD */
    uint8_t cmd_diag_due;           /* a command was handled: send CTRL_DIAG_CMD this tick */
    uint8_t log_quiet;              /* bit k: log kind k has lines not shown */
    uint32_t ticks_per_s;           /* the rate limits' second */
    ctrl_ratelog_t logs[CTRL_N_LOG];
    uint32_t drive_bad;             /* bit j: servo j lost or in fault since its last recovery */
    uint32_t recover_due;           /* bit j: resume asked for servo j's recovery (the platform
                                       runs it: co_recover, then ctrl_drive_ok) */
    ctrl_counters_t n;
} ctrl_t;

/* Defaults: two-layer CPG on the six pitch joints (rlj3 rlj4 rlj5 llj3 llj4 llj5, rhythm from
 * rlj3), 20 ms tick, all 22 servos watched, watchdog 3 ticks, heartbeat every 50 ticks, home 0,
 * stop ramp 250 ticks (5 s), heading reflex off. */
void ctrl_default_config(ctrl_config_t *cfg);
/* Validates cfg, initialises c (IDLE, posture = home). port must outlive c. */
int ctrl_init(ctrl_t *c, const ctrl_config_t *cfg, const port_t *port);
/* Boot: transmits the boot-up message (heartbeat state 0). */
void ctrl_boot(ctrl_t *c);
/* Pre-operational heartbeat while waiting for the first SYNC (lockstep). */
void ctrl_heartbeat_preop(ctrl_t *c);
/* One received frame. Returns CTRL_RX_*; for CTRL_RX_SYNC / _DUP *sync_counter is set. */
int ctrl_on_frame(ctrl_t *c, const proto_frame_t *f, uint8_t *sync_counter);
/* One tick for SYNC counter `counter` (1..240). Returns the CPG mode (>= 0) or a negative code. */
int ctrl_tick(ctrl_t *c, uint8_t counter);
/* The counter the next tick will carry when the controller produces SYNC. */
uint8_t ctrl_next_counter(const ctrl_t *c);
/* Transmits the last tick's frames again (answer to a repeated SYNC; no new tick). */
void ctrl_retransmit(ctrl_t *c);
/* Applies one command now, under the same policy as a CTRL_CMD frame (the host's command line
 * uses it before the first tick). Returns CTRL_OK, CTRL_E_REFUSED (c->last_result says why) or
 * the negative code of a failed store/load. */
int ctrl_command(ctrl_t *c, uint8_t command, uint8_t arg);
/* A drive (servo node) is lost or in fault (the CANopen master's heartbeat consumer, or its
 * state's fault bit): the posture is held (CTRL_HOLD_DRIVE) and EMCY `code` (info = node) goes
 * out with this tick's frames. resume then asks for its recovery (ctrl_t.recover_due) and is
 * refused (`stale`) until the platform reports it with ctrl_drive_ok(). */
void ctrl_drive_event(ctrl_t *c, uint8_t node, uint16_t code);
void ctrl_drive_ok(ctrl_t *c, uint8_t node);

#ifdef __cplusplus
}
#endif
#endif /* CTRL_APP_H */
