/*
 * can_codec - the CAN frame codec (firmware/proto, proto_decode) on frames from the bus.
 * Input: 12-byte frames (id 2 bytes little-endian, ids up to 0xFFF so some are beyond 11 bits;
 * length 0..15, so beyond 8 as well; flags 5 bits; 8 data bytes); a shorter tail is zero-padded.
 * Checks: a decoded frame was a classic data frame of at most 8 bytes with an 11-bit id; it
 * re-encodes to the same id and length; decode(encode(m)) encodes to the same frame again.
 */
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "fuzz_check.h"
#include "proto.h"

static void frame_from(const uint8_t *d, proto_frame_t *f)
{
    memset(f, 0, sizeof *f);
    f->id = (uint32_t)(d[0] | ((unsigned)d[1] << 8)) & 0x0FFFu;
    f->len = (uint8_t)(d[2] & 0x0Fu);
    f->flags = (uint8_t)(d[3] & 0x1Fu);
    memcpy(f->data, d + 4, 8);
}

static void one_frame(const uint8_t *d)
{
    proto_frame_t f, g, h;
    proto_msg_t m, m2;
    frame_from(d, &f);
    if (proto_decode(&f, &m) != PROTO_OK)
        return;
    FUZZ_CHECK(f.len <= 8u && (f.flags & 0x0Fu) == 0u && f.id <= 0x7FFu);
    FUZZ_CHECK(proto_encode(&m, &g) == PROTO_OK);
    FUZZ_CHECK(g.id == f.id && g.len == f.len);
    FUZZ_CHECK(proto_decode(&g, &m2) == PROTO_OK);
    FUZZ_CHECK(m.kind == m2.kind && m.node == m2.node);
    FUZZ_CHECK(proto_encode(&m2, &h) == PROTO_OK && memcmp(&g, &h, sizeof g) == 0);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    uint8_t buf[12];
    size_t at;
    for (at = 0u; at < size; at += 12u) {
        size_t k = size - at < 12u ? size - at : 12u;
        memset(buf, 0, sizeof buf);
        memcpy(buf, data + at, k);
        one_frame(buf);
    }
    return 0;
}
