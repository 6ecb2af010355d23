/*
 * ctrl_app - the whole controller application (firmware/app) fed a stream of frames from the bus,
 * ticking on SYNC. Input: byte 0 flags (bit 0: the controller produces SYNC itself, bit 1: learn
 * at once), then 12-byte frames (id 2 bytes, length, flags, 8 data bytes; as can_codec); with
 * bit 0 a frame whose first byte has bit 7 set also ticks.
 * Checks: init and every tick succeed; every transmitted servo target lies inside its joint's
 * limits.
 */
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "ctrl_app.h"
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

static int app_tx(void *user, const proto_frame_t *f)
{
    (void)user;
    if (f->id >= 0x201u && f->id <= 0x216u) {
        unsigned j = f->id - 0x201u;
        int16_t v = (int16_t)(uint16_t)(f->data[0] | (f->data[1] << 8));
        FUZZ_CHECK(f->len == 4u && v >= proto_joint_lo(j) && v <= proto_joint_hi(j));
    }
    return PORT_OK;
}

int LLVMFuzzerTestOneInput(const uint8_t *d, size_t n)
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
    FUZZ_CHECK(ctrl_init(&c, &cfg, &port) == CTRL_OK);
    if (n > 0u && (d[0] & 2u))
        (void)ctrl_command(&c, PROTO_CMD_LEARN, 0u);
    for (at = 1u; at + 12u <= n; at += 12u) {
        int ev;
        frame_from(d + at, &f);
        ev = ctrl_on_frame(&c, &f, &counter);
        if (ev == CTRL_RX_SYNC)
            FUZZ_CHECK(ctrl_tick(&c, counter) >= 0);
        else if (ev == CTRL_RX_SYNC_DUP)
            ctrl_retransmit(&c);
        else if (cfg.produce_sync && (d[at] & 0x80u))
            FUZZ_CHECK(ctrl_tick(&c, ctrl_next_counter(&c)) >= 0);
    }
    return 0;
}
