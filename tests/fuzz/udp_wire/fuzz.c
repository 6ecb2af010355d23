/*
 * udp_wire - python-can's udp_multicast datagram decoder (firmware/port/host/udp_wire.c) on
 * whatever arrives on the multicast group. Input: one datagram.
 * Checks: a decoded frame has at most 8 data bytes; it re-encodes, and a classic frame decodes
 * back to the same id, length, flags and data.
 */
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "fuzz_check.h"
#include "udp_wire.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    proto_frame_t f, g;
    uint8_t out[UDPW_ENCODED_MAX];
    int k;
    if (udpw_decode(data, size, &f) != UDPW_OK)
        return 0;
    FUZZ_CHECK(f.len <= 8u);
    k = udpw_encode(&f, 0u, out, sizeof out);
    FUZZ_CHECK(k > 0);
    if (f.flags & PROTO_FRAME_FD)
        return 0; /* FD payloads beyond 8 bytes are cut: no exact round trip */
    FUZZ_CHECK(udpw_decode(out, (size_t)k, &g) == UDPW_OK);
    FUZZ_CHECK(g.id == f.id && g.len == f.len && g.flags == f.flags && memcmp(g.data, f.data, f.len) == 0);
    return 0;
}
