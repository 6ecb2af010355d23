/*
 * co_master.h - the controller as CANopen master (CiA 301 NMT master, SDO client, heartbeat
 * consumer; CiA 402 drive bring-up): prefix co_.
 *
 * At start-up it brings every node of its node table from power-up to the cyclic exchange:
 *   1. NMT reset communication (all nodes), then wait for every node's boot-up (bounded; the
 *      reset is sent again at each retry interval; a node that never boots is CO_E_BOOTUP);
 *   2. each drive over SDO, all drives in parallel (one transfer outstanding per drive):
 *      read 0x1000 (must be a CiA 402 device) and 0x1008 (device name, a segmented upload);
 *      write 0x6060 = 8 (CSP) and read 0x6061 back; write 0x1017 (heartbeat time) and read it
 *      back; map RPDO1/TPDO1 as the DBC lays out SERVO_CMD/SERVO_STATE (disable the PDO, clear
 *      the count, write the entries, set the count, transmission type 1, enable) and read every
 *      mapping value back (a difference is CO_E_READBACK);
 *   3. the CiA 402 enable sequence on each drive: fault reset if it is in FAULT, shutdown (0x06),
 *      switch on (0x07), enable operation (0x0F), each step confirmed on the statusword (0x6041)
 *      within `state_polls` reads (else CO_E_STATE);
 *   4. NMT start (all nodes): the boot is done; SYNC and the CPG may run.
 * `boot` chooses how much of it runs: CO_BOOT_FULL (all), CO_BOOT_ENABLE (steps 1, 3, 4: the
 * drives keep a configuration they stored), CO_BOOT_NONE (step 4 only: drives already
 * configured and enabled, e.g. a controller that restarts on a running robot).
 *
 * Every SDO transfer has a timeout (`sdo_timeout_us`, retried `sdo_retries` times); an SDO abort
 * from a drive is CO_E_ABORT (with its abort code). Any error ends the boot: co_status() says
 * which node, which object, which code, in one line for the platform to print.
 *
 * After the boot the heartbeat consumer runs: co_tick() once per controller tick counts ticks
 * since each drive's last heartbeat; more than `hb_consumer_ticks`, or a heartbeat/boot-up that
 * is not "operational", is a lost drive: co_tick() returns CO_EV_LOST once per loss, with the
 * node. Counting ticks, not time, keeps lockstep runs deterministic.
 *
 * Deterministic: every request is sent from co_on_frame() (answers) or co_start(); only the
 * timeouts (co_poll) use time, and they fire only when something did not answer.
 * Static memory: the instance holds everything; frames and time through port.h.
 */
#ifndef CO_MASTER_H
#define CO_MASTER_H

#include <stdint.h>
#include "port.h"
#include "proto_frame.h"

#ifdef __cplusplus
extern "C" {
#endif

#define CO_OK 0
#define CO_E_NULL (-1)
#define CO_E_CONFIG (-2)   /* bad table or configuration */
#define CO_E_BOOTUP (-3)   /* a node sent no boot-up after the NMT reset */
#define CO_E_TIMEOUT (-4)  /* an SDO transfer got no answer */
#define CO_E_ABORT (-5)    /* a drive aborted an SDO transfer (co_status: the abort code) */
#define CO_E_READBACK (-6) /* a value read back differs from the one written / expected */
#define CO_E_STATE (-7)    /* the drive did not reach the CiA 402 state asked for */
#define CO_E_DEVICE (-8)   /* 0x1000 says the node is not a CiA 402 drive */
#define CO_E_PROTOCOL (-9) /* an SDO answer that does not fit the request */

#define CO_MAX_NODES 32u
#define CO_NODE_DRIVE 1u  /* CiA 402 drive: configured and enabled over SDO */
#define CO_NODE_SENSOR 2u /* boots and is started, no SDO */

#define CO_BOOT_FULL 0u
#define CO_BOOT_ENABLE 1u
#define CO_BOOT_NONE 2u

/* co_tick() events */
#define CO_EV_NONE 0
#define CO_EV_LOST 1 /* *node lost: heartbeat timeout or left operational */

/* the PDO layout of the DBC's SERVO_CMD_* / SERVO_STATE_* as CANopen mapping entries
 * (index << 16 | sub << 8 | bits; firmware/proto/cpgwalk_drive.eds, sim/bus/eds.py numbers them) */
#define CO_RPDO1_ENTRIES 3u
#define CO_TPDO1_ENTRIES 5u
extern const uint32_t co_rpdo1_map[CO_RPDO1_ENTRIES];
extern const uint32_t co_tpdo1_map[CO_TPDO1_ENTRIES];
/* the standard profile: CiA 402's own objects, for drives that cannot map ours
 * (firmware/proto/README.md, "PDO design"): RPDO1 = 0x6040 controlword + 0x607A target position
 * (6 bytes), TPDO1 = 0x6041 statusword + 0x6064 position actual (6 bytes) */
#define CO_STD_ENTRIES 2u
extern const uint32_t co_rpdo1_std_map[CO_STD_ENTRIES];
extern const uint32_t co_tpdo1_std_map[CO_STD_ENTRIES];

#define CO_PDO_COMPACT 0u  /* the DBC's SERVO_CMD/SERVO_STATE (manufacturer objects, SYNC echo) */
#define CO_PDO_STANDARD 1u /* CiA 402 objects; translated by co_pdo_to_wire / co_pdo_from_wire */

typedef struct {
    uint8_t node_id; /* 1..127 */
    uint8_t kind;    /* CO_NODE_DRIVE / CO_NODE_SENSOR */
    uint8_t joint;   /* canonical joint index of a drive (proto.h), 0xFF for sensors */
    uint8_t profile; /* CO_PDO_COMPACT / CO_PDO_STANDARD (drives) */
    int32_t pos_per_e4_q16; /* standard profile: the drive's position units per 1e-4 rad, Q15.16
                               (65536: units of 1e-4 rad; an encoder of 16384 counts per turn:
                               16384 / (2 pi) / 1e4 * 65536 = 17089), 1..2^30 */
} co_node_t;

/* The node list (node id <-> joint). co_default_nodes() fills it from the one place the
 * firmware has it today (proto.h: servo node = joint + 1, IMU 23, feet 24/25); a generated
 * joint table can fill the same struct later. */
typedef struct {
    co_node_t node[CO_MAX_NODES];
    uint8_t n_nodes;
} co_node_table_t;

typedef struct {
    uint8_t boot;               /* CO_BOOT_* */
    uint8_t sdo_retries;        /* extra tries of a transfer that timed out, 0..5 */
    uint8_t state_polls;        /* statusword reads per enable step, 1..50 */
    uint8_t bootup_retries;     /* NMT resets sent again while boot-ups are missing, 0..10 */
    uint16_t heartbeat_ms;      /* written to each drive's 0x1017, 1..65535 */
    uint16_t hb_consumer_ticks; /* ticks without a drive heartbeat = lost, 1..65535 */
    uint32_t sdo_timeout_us;    /* one SDO request, 1000..10000000 */
    uint32_t bootup_timeout_us; /* NMT reset -> all boot-ups, per try, 1000..60000000 */
} co_config_t;

/* one drive's SDO client and bring-up script position */
typedef struct {
    uint8_t step;       /* script step */
    uint8_t polls;      /* statusword reads in this step */
    uint8_t tries;      /* sends of the current request */
    uint8_t busy;       /* a request is outstanding */
    uint8_t seg_toggle; /* segmented upload: the next toggle bit */
    uint8_t name_len;
    uint8_t done;       /* reached OPERATION ENABLED */
    uint8_t booted;     /* boot-up seen after our NMT reset */
    uint8_t hb_state;   /* last heartbeat state */
    uint8_t lost;       /* reported lost (CO_EV_LOST) */
    uint16_t status;    /* last statusword read */
    uint16_t hb_age;    /* ticks since its last heartbeat */
    uint64_t deadline_us;
    proto_frame_t req; /* the outstanding request (sent again on timeout) */
    char name[24];      /* 0x1008, for the log */
} co_drive_t;

typedef struct {
    co_config_t cfg;
    co_node_table_t table;
    const port_t *port;
    uint8_t phase;          /* CO_PH_* (co_master.c) */
    uint8_t boot_tries;
    int error;              /* the error that ended the boot (CO_OK while none) */
    uint8_t err_node;
    uint16_t err_index;
    uint8_t err_sub;
    uint32_t err_code;      /* SDO abort code, or the value read back */
    uint64_t boot_deadline_us;
    uint64_t t_start_us, t_done_us;
    uint32_t tx_frames, rx_frames, sdo_transfers, sdo_timeouts;
    uint32_t sdo_stale;     /* late answers to requests sent again, ignored */
    co_drive_t drive[CO_MAX_NODES];
} co_master_t;

void co_default_config(co_config_t *cfg);
/* The 22 servos (drives, node = joint + 1), the IMU and the two foot sensors. */
void co_default_nodes(co_node_table_t *t);
int co_init(co_master_t *m, const co_config_t *cfg, const co_node_table_t *t, const port_t *port);
/* Starts the boot (sends the NMT reset, or with CO_BOOT_NONE the NMT start). */
int co_start(co_master_t *m);
/* One received frame. Returns 1 if the master consumed it (SDO answers, boot-ups and
 * heartbeats of its nodes during the boot), 0 if the application should see it too. */
int co_on_frame(co_master_t *m, const proto_frame_t *f);
/* Timeouts (call whenever the platform wakes up). */
void co_poll(co_master_t *m);
/* CO_OK while the boot runs or is done; the error once it failed. */
int co_result(const co_master_t *m);
int co_boot_done(const co_master_t *m);
/* The earliest time co_poll() has something to do (UINT64_MAX: nothing). */
uint64_t co_next_deadline_us(const co_master_t *m);
/* After the boot: once per controller tick. Returns CO_EV_LOST with *node, or CO_EV_NONE. */
int co_tick(co_master_t *m, uint8_t *node);
/* After the boot: fault reset and the enable sequence again on drive `node` (the operator's
 * command after a drive fault). CO_OK when started. */
int co_recover(co_master_t *m, uint8_t node);
/* 1 while a recovery runs. */
int co_busy(const co_master_t *m);
/* 1 when drive `node` went through the enable sequence (boot or recovery) and nothing is pending. */
int co_drive_ready(const co_master_t *m, uint8_t node);
/* The standard profile on the wire (after the boot, for drives with CO_PDO_STANDARD): the
 * application's compact SERVO_CMD (0x200+n, 4 bytes) becomes controlword + target position
 * (6 bytes), and a drive's statusword + position actual (0x180+n, 6 bytes) becomes a compact
 * SERVO_STATE (position, status bits from the statusword, velocity and effort 0) stamped with
 * `counter`, the last SYNC counter the controller sent (the SYNC it answers: the controller is
 * the SYNC producer). Both return 1 and fill *out when they translated, 0 to pass `in` as it is. */
int co_pdo_to_wire(const co_master_t *m, const proto_frame_t *in, proto_frame_t *out);
int co_pdo_from_wire(const co_master_t *m, const proto_frame_t *in, uint8_t counter, proto_frame_t *out);
/* A one-line text of the error (or "ok"), into buf. */
void co_status(const co_master_t *m, char *buf, unsigned n);

#ifdef __cplusplus
}
#endif
#endif /* CO_MASTER_H */
