/*
 * fuzz_decoders.c - libFuzzer target for everything that reads bytes from the bus:
 *   selector 0: the CAN frame codec (proto_decode), with decode/encode/decode idempotence;
 *   selector 1: python-can's UDP wire format decoder (udpw_decode), with re-encode round trip;
 *   selector 2: the whole controller application fed a stream of frames (12 bytes each:
 *               id, length, flags, 8 data bytes), ticking on SYNC; every transmitted servo
 *               target must lie inside its joint's limits.
 * Built and run by tests/bus/test_fuzz.py (clang -fsanitize=fuzzer,address,undefined).
 */
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "ctrl_app.h"
#include "proto.h"
#include "udp_wire.h"

static void check(int ok)
{
    if (!ok)
        abort();
}

static void frame_from(const uint8_t *d, proto_frame_t *f)
{
    memset(f, 0, sizeof *f);
    f->id = (uint32_t)(d[0] | ((unsigned)d[1] << 8)) & 0x0FFFu; /* a few ids above 0x7FF too */
    f->len = (uint8_t)(d[2] & 0x0Fu);                           /* 0..15: beyond 8 as well */
    f->flags = (uint8_t)(d[3] & 0x1Fu);
    memcpy(f->data, d + 4, 8);
}

static void fuzz_codec(const uint8_t *d, size_t n)
{
    uint8_t buf[12] = {0};
    proto_frame_t f, g;
    proto_msg_t m, m2;
    memcpy(buf, d, n < sizeof buf ? n : sizeof buf);
    frame_from(buf, &f);
    if (proto_decode(&f, &m) != PROTO_OK)
        return;
    check(f.len <= 8u && (f.flags & 0x0Fu) == 0u && f.id <= 0x7FFu);
    check(proto_encode(&m, &g) == PROTO_OK);
    check(g.id == f.id && g.len == f.len);
    check(proto_decode(&g, &m2) == PROTO_OK);
    check(memcmp(&m, &m2, sizeof m) == 0 || (m.kind == m2.kind && m.node == m2.node));
    {
        proto_frame_t h;
        check(proto_encode(&m2, &h) == PROTO_OK && memcmp(&g, &h, sizeof g) == 0);
    }
}

static void fuzz_wire(const uint8_t *d, size_t n)
{
    proto_frame_t f, g;
    uint8_t out[UDPW_ENCODED_MAX];
    int k;
    if (udpw_decode(d, n, &f) != UDPW_OK)
        return;
    check(f.len <= 8u);
    k = udpw_encode(&f, 0u, out, sizeof out);
    check(k > 0);
    if (f.flags & PROTO_FRAME_FD)
        return; /* FD payloads beyond 8 bytes are cut: no exact round trip */
    check(udpw_decode(out, (size_t)k, &g) == UDPW_OK);
    check(g.id == f.id && g.len == f.len && g.flags == f.flags && memcmp(g.data, f.data, f.len) == 0);
}

static int app_tx(void *user, const proto_frame_t *f)
{
    (void)user;
    if (f->id >= 0x201u && f->id <= 0x216u) {
        unsigned j = f->id - 0x201u;
        int16_t v = (int16_t)(uint16_t)(f->data[0] | (f->data[1] << 8));
        check(f->len == 4u && v >= proto_joint_lo(j) && v <= proto_joint_hi(j));
    }
    return PORT_OK;
}

static void fuzz_app(const uint8_t *d, size_t n)
{
    static ctrl_t c;
    static const port_t port = {0, 0, app_tx, 0, 0, 0};
    ctrl_config_t cfg;
    proto_frame_t f;
    uint8_t counter;
    size_t at;
    ctrl_default_config(&cfg);
    cfg.tick_us = 5000u; /* fewer oscillator sub-steps per tick: more ticks per second of fuzzing */
    if (n > 0u && (d[0] & 1u))
        cfg.produce_sync = 1u;
    check(ctrl_init(&c, &cfg, &port) == CTRL_OK);
    if (n > 0u && (d[0] & 2u))
        (void)ctrl_command(&c, PROTO_CMD_LEARN, 0u);
    for (at = 1u; at + 12u <= n; at += 12u) {
        int ev;
        frame_from(d + at, &f);
        ev = ctrl_on_frame(&c, &f, &counter);
        if (ev == CTRL_RX_SYNC)
            check(ctrl_tick(&c, counter) >= 0);
        else if (ev == CTRL_RX_SYNC_DUP)
            ctrl_retransmit(&c);
        else if (cfg.produce_sync && (d[at] & 0x80u))
            check(ctrl_tick(&c, ctrl_next_counter(&c)) >= 0);
    }
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 1u)
        return 0;
    switch (data[0] % 3u) {
    case 0: fuzz_codec(data + 1, size - 1u); break;
    case 1: fuzz_wire(data + 1, size - 1u); break;
    default: fuzz_app(data + 1, size - 1u); break;
    }
    return 0;
}
