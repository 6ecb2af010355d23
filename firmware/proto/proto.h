/*
 * proto.h - the cpgwalk CAN protocol: identifiers, node table and the frame codec.
 *
 * The one description of the protocol is cpgwalk.dbc next to this file; this codec is written
 * by hand against it and tests/bus/test_codec.py proves, message by message and over random and
 * edge signal values, that it encodes and decodes exactly as cantools does with that DBC.
 *
 * Layout: CANopen CiA 301 predefined connection set, CiA 402 cyclic synchronous position (CSP).
 *   0x000        NMT                     0x080        SYNC (counter 1..240)
 *   0x080+node   EMCY                    0x700+node   heartbeat / boot-up
 *   0x180+node   TPDO1 (servo state, IMU gyro, foot, controller status)
 *   0x200+node   RPDO1 (servo target, controller command)
 *   0x280+node   TPDO2 (IMU accelerometer, controller diagnostics)
 *   0x300+node   RPDO2 (controller teacher samples)
 *   0x380+node   TPDO3 (controller command diagnostics)
 *   0x580+node   SDO response (server -> client), servo nodes
 *   0x600+node   SDO request (client -> server), servo nodes
 * Nodes: 1..22 servos in SimSpark order (proto_joint_name), 23 IMU, 24 right foot, 25 left foot,
 * 32 the controller.
 *
 * Values are the raw integers of the wire (bus units, see CONTRACT.md): positions 1e-4 rad/LSB,
 * velocities 1e-3 rad/s/LSB, efforts 1e-3 N m/LSB, the rest as the DBC scales them. No floating
 * point, no heap, no globals except the constant node table.
 *
 * Every decoded frame is checked: standard id known, exact length, every signal inside the DBC's
 * [min, max] (for targets and teacher samples that is the joint's limit range). Anything else is
 * an error code and nothing is written to the output except on success.
 */
#ifndef PROTO_H
#define PROTO_H

#include <stdint.h>
#include "proto_frame.h"

#ifdef __cplusplus
extern "C" {
#endif

/* return codes */
#define PROTO_OK 0
#define PROTO_E_NULL (-1)   /* NULL argument */
#define PROTO_E_ID (-2)     /* unknown identifier, extended/remote/error/FD frame */
#define PROTO_E_LEN (-3)    /* data length differs from the DBC's */
#define PROTO_E_RANGE (-4)  /* a signal outside the DBC's [min, max] */
#define PROTO_E_KIND (-5)   /* encode: unknown message kind */
#define PROTO_E_NODE (-6)   /* encode: node id not valid for the kind */

/* node ids */
#define PROTO_N_SERVOS 22
#define PROTO_NODE_SERVO_FIRST 1
#define PROTO_NODE_SERVO_LAST 22
#define PROTO_NODE_IMU 23
#define PROTO_NODE_FOOT_R 24
#define PROTO_NODE_FOOT_L 25
#define PROTO_NODE_CTRL 32

/* function codes (COB-ID = function + node) */
#define PROTO_FC_NMT 0x000u
#define PROTO_FC_SYNC 0x080u
#define PROTO_FC_EMCY 0x080u
#define PROTO_FC_TPDO1 0x180u
#define PROTO_FC_RPDO1 0x200u
#define PROTO_FC_TPDO2 0x280u
#define PROTO_FC_RPDO2 0x300u
#define PROTO_FC_TPDO3 0x380u
#define PROTO_FC_SDO_TX 0x580u /* SDO server -> client (the drive's answers) */
#define PROTO_FC_SDO_RX 0x600u /* SDO client -> server (the controller's requests) */
#define PROTO_FC_HB 0x700u

/* SYNC counter (CiA 301 synchronous counter overflow value 240): SYNC carries 1..240; every
 * frame that answers or refers to a SYNC echoes it; 0 in an echo means "no SYNC seen yet". */
#define PROTO_SYNC_MAX 240u

/* NMT commands and heartbeat states (CiA 301) */
#define PROTO_NMT_START 1u
#define PROTO_NMT_STOP 2u
#define PROTO_NMT_PREOP 128u
#define PROTO_NMT_RESET_NODE 129u
#define PROTO_NMT_RESET_COMM 130u
#define PROTO_HB_BOOTUP 0u
#define PROTO_HB_STOPPED 4u
#define PROTO_HB_OPERATIONAL 5u
#define PROTO_HB_PREOP 127u

/* EMCY error codes used (CiA 301 table 21) */
#define PROTO_EMCY_NO_ERROR 0x0000u
#define PROTO_EMCY_GENERIC 0x1000u
#define PROTO_EMCY_PDO_LENGTH 0x8210u   /* PDO not processed due to length error */
#define PROTO_EMCY_RPDO_TIMEOUT 0x8250u /* a cyclic input stopped arriving (the watchdog) */
#define PROTO_EMCY_HEARTBEAT 0x8130u    /* heartbeat / life guard error (a drive lost) */
/* the controller's EMCY for a drive that reports FAULT (CiA 402 statusword / compact fault bit):
 * device specific class, info = the drive's node */
#define PROTO_EMCY_DRIVE_FAULT 0xFF20u
/* the controller's answer to a CTRL_CMD it did not carry out: class 0xFF00 "device specific"
 * (CiA 301 leaves the low byte to the manufacturer): 0xFF00 | PROTO_CMD_REFUSED_* or
 * PROTO_CMD_FAILED, info = the command */
#define PROTO_EMCY_CMD_ANSWER 0xFF00u
#define PROTO_EMCY_REG_GENERIC 0x01u    /* error register bit 0 */
#define PROTO_EMCY_REG_COMM 0x10u       /* error register bit 4: communication */

/* servo state bits (SERVO_STATE_* bits 48..51) */
#define PROTO_SERVO_ENABLED 0x01u
#define PROTO_SERVO_FAULT 0x02u
#define PROTO_SERVO_TARGET_REACHED 0x04u
#define PROTO_SERVO_LIMIT_ACTIVE 0x08u
#define PROTO_SERVO_STATUS_MASK 0x0Fu
/* servo control bits (SERVO_CMD_* bits 16..18) */
#define PROTO_SERVO_CTL_ENABLE 0x01u
#define PROTO_SERVO_CTL_HOLD 0x02u
#define PROTO_SERVO_CTL_FAULT_RESET 0x04u
#define PROTO_SERVO_CTL_MASK 0x07u

/* controller commands (CTRL_CMD.command) */
#define PROTO_CMD_LEARN 1u
#define PROTO_CMD_STOP 2u
#define PROTO_CMD_FREE_RUN 3u
#define PROTO_CMD_STORE 4u
#define PROTO_CMD_LOAD 5u
#define PROTO_CMD_RESUME 6u
#define PROTO_CMD_HOLD 7u
/* what became of a command (CTRL_DIAG_CMD.last_result; low byte of the EMCY answer) */
#define PROTO_CMD_ACCEPTED 0u
#define PROTO_CMD_REFUSED_STATE 1u     /* not allowed in the controller's state */
#define PROTO_CMD_REFUSED_UNLEARNED 2u /* needs learned parameters, there are none */
#define PROTO_CMD_REFUSED_STALE 3u     /* resume while watched servo states are stale */
#define PROTO_CMD_REFUSED_ARG 4u       /* argument out of range (slot > 3, nonzero for the rest) */
#define PROTO_CMD_REFUSED_QUEUE 5u     /* more commands in one tick than the queue holds */
#define PROTO_CMD_FAILED 6u            /* accepted, but the store/load/import failed */
#define PROTO_CMD_RESULT_MAX 6u
/* parameter slots of store/load (CTRL_CMD.arg) */
#define PROTO_NV_SLOTS 4u

/* teacher banks: bank b carries the joints of canonical index 3b, 3b+1, 3b+2 */
#define PROTO_TEACH_BANKS 8u
#define PROTO_TEACH_PER_BANK 3u

typedef enum {
    PROTO_MSG_NONE = 0,
    PROTO_MSG_NMT,         /* 0x000 */
    PROTO_MSG_SYNC,        /* 0x080 */
    PROTO_MSG_EMCY,        /* 0x080 + node, nodes 1..25, 32 */
    PROTO_MSG_HEARTBEAT,   /* 0x700 + node, nodes 1..25, 32 */
    PROTO_MSG_SERVO_STATE, /* 0x180 + node, nodes 1..22 */
    PROTO_MSG_SERVO_CMD,   /* 0x200 + node, nodes 1..22 */
    PROTO_MSG_IMU_GYRO,    /* 0x197 */
    PROTO_MSG_IMU_ACCEL,   /* 0x297 */
    PROTO_MSG_FOOT,        /* 0x198 right, 0x199 left */
    PROTO_MSG_CTRL_STATUS, /* 0x1A0 */
    PROTO_MSG_CTRL_DIAG,   /* 0x2A0 */
    PROTO_MSG_CTRL_CMD,    /* 0x220 */
    PROTO_MSG_CTRL_TEACH,  /* 0x320 */
    PROTO_MSG_CTRL_DIAG_CMD, /* 0x3A0 */
    PROTO_MSG_SDO_REQ,     /* 0x600 + node, servo nodes 1..22 */
    PROTO_MSG_SDO_RESP,    /* 0x580 + node, servo nodes 1..22 */
    PROTO_MSG_COUNT
} proto_msg_kind_t;

typedef struct { uint8_t command, node; } proto_nmt_t;
typedef struct { uint8_t counter; } proto_sync_t;
typedef struct { uint16_t error_code; uint8_t error_register, info, counter; } proto_emcy_t;
typedef struct { uint8_t state; } proto_heartbeat_t;
typedef struct {
    int16_t position; /* 1e-4 rad */
    int16_t velocity; /* 1e-3 rad/s */
    int16_t effort;   /* 1e-3 N m */
    uint8_t status;   /* PROTO_SERVO_* bits */
    uint8_t counter;  /* SYNC echo */
} proto_servo_state_t;
typedef struct {
    int16_t target;   /* 1e-4 rad, inside the joint's limits */
    uint8_t control;  /* PROTO_SERVO_CTL_* bits */
    uint8_t counter;  /* the tick's SYNC counter */
} proto_servo_cmd_t;
typedef struct { int16_t x, y, z; uint8_t counter; } proto_vec3_t; /* gyro 1e-3 rad/s, accel 1e-2 m/s^2 */
typedef struct {
    int16_t force_z;  /* 1e-2 N */
    int16_t cop_x, cop_y; /* 1e-4 m */
    uint8_t contact;  /* 0/1 */
    uint8_t counter;
} proto_foot_t;
typedef struct {
    uint8_t mode, stage, teacher_needed, hold;
    uint16_t omega;   /* 1e-3 rad/s */
    uint16_t k;       /* 1e-4 */
    uint16_t error;   /* 1e-4 (fraction of amplitude) */
    uint8_t counter;
} proto_ctrl_status_t;
typedef struct {
    uint16_t rx_malformed, rx_lost, rx_duplicate; /* saturating */
    uint8_t overflow;                            /* saturating */
    uint8_t counter;
} proto_ctrl_diag_t;
typedef struct {
    /* saturating counts of refused commands per reason, and of accepted ones that failed */
    uint8_t refused_state, refused_unlearned, refused_stale, refused_arg, refused_queue, failed;
    uint8_t last_command; /* 0 before the first command, else 1..7 */
    uint8_t last_result;  /* PROTO_CMD_ACCEPTED / _REFUSED_* / _FAILED of that command */
    uint8_t learned;      /* 1: valid learned parameters (store and free_run are possible) */
    uint8_t stopping;     /* 1: the stop ramp to the home posture is running */
    uint8_t counter;
} proto_ctrl_diag_cmd_t;
typedef struct { uint8_t command, arg, counter; } proto_ctrl_cmd_t;
/* One SDO frame (CiA 301) as the DBC splits it: command specifier, multiplexer, data. In a
 * segment frame bytes 1..7 are data, i.e. index, subindex and data hold those bytes; the SDO
 * client (firmware/canopen) works on the raw frame, the codec decodes it for tools and checks. */
typedef struct {
    uint8_t command;
    uint16_t index;
    uint8_t subindex;
    uint32_t data;
} proto_sdo_t;
typedef struct {
    uint8_t bank;     /* 0..7 */
    uint8_t counter;
    int16_t q[PROTO_TEACH_PER_BANK]; /* 1e-4 rad; slots without a joint (bank 7) are 0 */
} proto_ctrl_teach_t;

typedef struct {
    uint8_t kind; /* proto_msg_kind_t */
    uint8_t node; /* the node the COB-ID names (sender of TPDO/EMCY/HB, receiver of RPDO) */
    union {
        proto_nmt_t nmt;
        proto_sync_t sync;
        proto_emcy_t emcy;
        proto_heartbeat_t hb;
        proto_servo_state_t servo_state;
        proto_servo_cmd_t servo_cmd;
        proto_vec3_t vec3;
        proto_foot_t foot;
        proto_ctrl_status_t status;
        proto_ctrl_diag_t diag;
        proto_ctrl_diag_cmd_t diag_cmd;
        proto_ctrl_cmd_t cmd;
        proto_ctrl_teach_t teach;
        proto_sdo_t sdo;
    } u;
} proto_msg_t;

/* Decodes f into *m. Returns PROTO_OK, or PROTO_E_ID / PROTO_E_LEN / PROTO_E_RANGE (then *m is
 * left untouched). */
int proto_decode(const proto_frame_t *f, proto_msg_t *m);
/* Encodes *m into *f (id, len, data; unused bytes 0). Returns PROTO_OK or PROTO_E_KIND /
 * PROTO_E_NODE / PROTO_E_RANGE (then *f is left untouched). */
int proto_encode(const proto_msg_t *m, proto_frame_t *f);

/* SYNC counter arithmetic, modulo the 1..240 cycle. */
uint8_t proto_sync_next(uint8_t counter);            /* 240 -> 1; 0 -> 1 */
/* how many SYNCs from `from` to `to` (0..239); 0 when equal; from == 0 counts as 240 */
unsigned proto_sync_delta(uint8_t from, uint8_t to);

/* ---- node table ---- */
/* Servo node of canonical joint index j (0..21) is j + 1. */
const char *proto_joint_name(unsigned joint); /* "hj1" ... "llj6"; NULL when out of range */
int proto_joint_index(const char *name);       /* the inverse; -1 when unknown */
/* Joint limits in bus units (1e-4 rad), rounded inwards from the SimSpark NAO limits. */
int16_t proto_joint_lo(unsigned joint);
int16_t proto_joint_hi(unsigned joint);
/* 1 for node ids that have EMCY and heartbeat objects (1..25, 32) */
int proto_node_known(unsigned node);

#ifdef __cplusplus
}
#endif
#endif /* PROTO_H */
