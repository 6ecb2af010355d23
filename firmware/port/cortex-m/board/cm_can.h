/*
 * CAN driver interface of the Cortex-M port, prefix cm_can_.
 *
 * The application side (main loop, port.h's can_tx) and the interrupt side of a CAN peripheral
 * meet in two single-producer/single-consumer rings of proto_frame_t:
 *   RX: the peripheral's receive interrupt calls cm_can_isr_rx_push() for every frame it takes out
 *       of its FIFO; the main loop takes them with cm_can_rx().
 *   TX: the application queues frames with cm_can_tx(), which then calls cm_can_hw_kick(); the
 *       peripheral driver moves frames into free transmit mailboxes with cm_can_isr_tx_pop() (from
 *       cm_can_hw_kick() and from its transmit-complete interrupt).
 * What a real peripheral driver (bxCAN on STM32F4, MCAN on an SAM/STM32G4, ...) must provide is
 * the three cm_can_hw_* functions below: they are weak here and do nothing, so that without a
 * peripheral (QEMU) frames simply wait in the TX ring, where the golden runner picks them up.
 * Overflows are counted, never blocking: a full RX ring drops the new frame, a full TX ring refuses
 * it (can_tx then returns PORT_E_IO and the application counts a transmit error).
 */
#ifndef CM_CAN_H
#define CM_CAN_H

#include <stdint.h>

#include "proto_frame.h"

#define CM_CAN_RX_SLOTS 64u /* power of two: a tick's worth of sensor frames with room to spare */
#define CM_CAN_TX_SLOTS 32u /* power of two: one tick's frames (CTRL_TX_MAX = 28) */

typedef struct {
    uint32_t rx_frames, rx_overflow, tx_frames, tx_overflow;
} cm_can_stats_t;

/* Empties both rings and calls cm_can_hw_init(bitrate). */
void cm_can_init(uint32_t bitrate);
/* Main loop: next received frame into *f; 1 if there was one, else 0. */
int cm_can_rx(proto_frame_t *f);
/* Application: queue a frame for transmission; 0, or -1 when the TX ring is full. */
int cm_can_tx(const proto_frame_t *f);
/* Interrupt side: a received frame; 0, or -1 (dropped, counted) when the RX ring is full. */
int cm_can_isr_rx_push(const proto_frame_t *f);
/* Interrupt side: the next frame to transmit into *f; 1 if there was one, else 0. */
int cm_can_isr_tx_pop(proto_frame_t *f);
void cm_can_get_stats(cm_can_stats_t *s);

/* Peripheral hooks (weak, empty by default): set the bit timing and filters and enable the RX
 * and TX-complete interrupts; start transmitting if a mailbox is free. */
void cm_can_hw_init(uint32_t bitrate);
void cm_can_hw_kick(void);

#endif /* CM_CAN_H */
