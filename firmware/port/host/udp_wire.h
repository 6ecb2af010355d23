/*
 * udp_wire.h - python-can's udp_multicast wire format: one CAN frame per UDP datagram, as a
 * msgpack map (python-can 4.6.1, can/interfaces/udp_multicast/utils.py pack_message):
 *   {"timestamp": float64, "arbitration_id": int, "is_extended_id": bool,
 *    "is_remote_frame": bool, "is_error_frame": bool, "channel": nil|str|int, "dlc": int,
 *    "data": bin, "is_fd": bool, "bitrate_switch": bool, "error_state_indicator": bool}
 * The encoder writes exactly these 11 keys (python-can turns the map into can.Message keyword
 * arguments, so no other key may appear). The decoder reads a bounded subset of msgpack (maps of
 * at most 16 scalar entries; nil, bool, ints, floats, str, bin; no nesting) and refuses anything
 * else. Pure functions, no allocation: fuzzed by tests/fuzz/udp_wire.
 */
#ifndef UDP_WIRE_H
#define UDP_WIRE_H

#include <stddef.h>
#include <stdint.h>
#include "proto_frame.h"

#define UDPW_OK 0
#define UDPW_E_FORMAT (-1) /* not a map of the expected shape */
#define UDPW_E_TRUNC (-2)  /* datagram ends inside an item */
#define UDPW_E_SPACE (-3)  /* encode: output buffer too small */
#define UDPW_E_FIELD (-4)  /* missing arbitration_id/data, or dlc disagreeing with data */

#define UDPW_MAX_DATAGRAM 4096 /* python-can's receive buffer (max_buffer) */
#define UDPW_ENCODED_MAX 200   /* an encoded classic frame is < 200 bytes */

/* Encodes f with the given timestamp (IEEE-754 binary64 bits of the seconds, the caller forms
 * them) into out; returns the length or UDPW_E_SPACE. */
int udpw_encode(const proto_frame_t *f, uint64_t timestamp_bits, uint8_t *out, size_t cap);
/* Decodes one datagram into *f (flags: EXT, RTR, ERR, FD as the map says; data beyond 8 bytes
 * of an FD frame is dropped and the FD flag set). Returns UDPW_OK or a negative code. */
int udpw_decode(const uint8_t *in, size_t len, proto_frame_t *f);

#endif /* UDP_WIRE_H */
