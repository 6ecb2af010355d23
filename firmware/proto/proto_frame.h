/*
 * proto_frame.h - one classic CAN frame as the codec and the port layer exchange it.
 *
 * Kept apart from the codec so the port interface (port/port.h) can carry frames without
 * knowing the message set.
 */
#ifndef PROTO_FRAME_H
#define PROTO_FRAME_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define PROTO_FRAME_EXT 0x01u /* 29-bit identifier (the protocol uses none; counted as malformed) */
#define PROTO_FRAME_RTR 0x02u /* remote request (the protocol uses none) */
#define PROTO_FRAME_ERR 0x04u /* error frame reported by the transport */
#define PROTO_FRAME_FD  0x08u /* CAN FD frame (the protocol is classic CAN only) */

typedef struct {
    uint32_t id;      /* 11-bit identifier (COB-ID) unless PROTO_FRAME_EXT */
    uint8_t len;      /* data length 0..8 (a transport may report more for FD; rejected) */
    uint8_t flags;    /* PROTO_FRAME_* */
    uint8_t data[8];
} proto_frame_t;

#ifdef __cplusplus
}
#endif
#endif /* PROTO_FRAME_H */
