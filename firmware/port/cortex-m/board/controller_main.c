/*
 * The controller firmware for a Cortex-M board: the application (firmware/app) in real-time mode,
 * the controller producing SYNC every tick from the SysTick deadline.
 *
 *   boot: the CANopen master (firmware/canopen, the same code as cpgwalk-fw's) brings the drives
 *         up: NMT reset, boot-ups, SDO configuration, CiA 402 enable, NMT start; a failure stops
 *         here (cm_exit: what a board does);
 *   loop: hand every received CAN frame to co_on_frame() and ctrl_on_frame(); at each tick
 *         deadline run co_tick() (heartbeat consumer) and ctrl_tick() (it transmits SYNC and the
 *         tick's frames through cm_can); otherwise sleep until the next interrupt (CAN receive,
 *         SysTick).
 *
 * CM_CORE_HZ is the board's core clock (SysTick source): 25 MHz on MPS2 (AN386), 16 MHz on the
 * micro:bit's nRF51. The image builds and links for both QEMU boards (its size and stack are the
 * figures of `make bench`); it needs a CAN peripheral driver (cm_can.h's hooks) to talk to servos.
 */
#include <stddef.h>

#include "cm_can.h"
#include "cm_port.h"
#include "cm_timer.h"
#include "co_master.h"
#include "ctrl_app.h"

#ifndef CM_CORE_HZ
#define CM_CORE_HZ 16000000u
#endif
#define CM_CAN_BITRATE 1000000u /* classic CAN at 1 Mbit/s (bus load: firmware/proto/busload.py) */

static ctrl_t ctrl;
static ctrl_config_t cfg;
static co_master_t co;
static co_config_t co_cfg;
static co_node_table_t nodes;
static port_t port;

int main(void)
{
    proto_frame_t f;
    uint8_t counter, node;

    ctrl_default_config(&cfg);
    cfg.produce_sync = 1u;
    cfg.drive_fault_hold = 1u;
    co_default_config(&co_cfg);
    co_default_nodes(&nodes);
    cm_port_make(&port, NULL);
    cm_can_init(CM_CAN_BITRATE);
    if (ctrl_init(&ctrl, &cfg, &port) != CTRL_OK || co_init(&co, &co_cfg, &nodes, &port) != CO_OK ||
        cm_timer_init(CM_CORE_HZ, cfg.tick_us) != 0) {
        return 1; /* configuration error: cm_exit() decides what a board does */
    }
    ctrl_boot(&ctrl);
    (void)co_start(&co);
    while (!co_boot_done(&co)) { /* bounded: every wait of the master has its timeout */
        while (cm_can_rx(&f)) {
            if (!co_on_frame(&co, &f))
                (void)ctrl_on_frame(&ctrl, &f, &counter);
        }
        co_poll(&co);
        if (co_result(&co) != CO_OK)
            return 2; /* a drive missing or refusing: co_status() has the line */
        cm_timer_idle();
    }
    for (;;) {
        while (cm_can_rx(&f)) {
            if (!co_on_frame(&co, &f))
                (void)ctrl_on_frame(&ctrl, &f, &counter);
        }
        if (cm_timer_take_tick()) {
            while (co_tick(&co, &node) == CO_EV_LOST)
                ctrl_drive_event(&ctrl, node, PROTO_EMCY_HEARTBEAT);
            (void)ctrl_tick(&ctrl, ctrl_next_counter(&ctrl));
        } else {
            cm_timer_idle();
        }
    }
}
