/*
 * The controller firmware for a Cortex-M board: the application (firmware/app) in real-time mode,
 * the controller producing SYNC every tick from the SysTick deadline.
 *
 *   loop: hand every received CAN frame to ctrl_on_frame(); at each tick deadline run ctrl_tick()
 *         (it transmits SYNC and the tick's frames through cm_can); otherwise sleep until the next
 *         interrupt (CAN receive, SysTick).
 *
 * CM_CORE_HZ is the board's core clock (SysTick source): 25 MHz on MPS2 (AN386), 16 MHz on the
 * micro:bit's nRF51. The image builds and links for both QEMU boards (its size and stack are the
 * figures of `make bench`); it needs a CAN peripheral driver (cm_can.h's hooks) to talk to servos.
 */
#include <stddef.h>

#include "cm_can.h"
#include "cm_port.h"
#include "cm_timer.h"
#include "ctrl_app.h"

#ifndef CM_CORE_HZ
#define CM_CORE_HZ 16000000u
#endif
#define CM_CAN_BITRATE 1000000u /* classic CAN at 1 Mbit/s (bus load: firmware/proto/busload.py) */

static ctrl_t ctrl;
static ctrl_config_t cfg;
static port_t port;

int main(void)
{
    proto_frame_t f;
    uint8_t counter;

    ctrl_default_config(&cfg);
    cfg.produce_sync = 1u;
    cm_port_make(&port, NULL);
    cm_can_init(CM_CAN_BITRATE);
    if (ctrl_init(&ctrl, &cfg, &port) != CTRL_OK || cm_timer_init(CM_CORE_HZ, cfg.tick_us) != 0) {
        return 1; /* configuration error: cm_exit() decides what a board does */
    }
    ctrl_boot(&ctrl);
    for (;;) {
        while (cm_can_rx(&f)) {
            (void)ctrl_on_frame(&ctrl, &f, &counter);
        }
        if (cm_timer_take_tick()) {
            (void)ctrl_tick(&ctrl, ctrl_next_counter(&ctrl));
        } else {
            cm_timer_idle();
        }
    }
}
