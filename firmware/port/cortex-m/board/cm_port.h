/*
 * port.h (firmware/port/port.h) for a Cortex-M board, prefix cm_port_: time from cm_timer, CAN
 * transmit into cm_can's TX ring. Logging is optional (the QEMU runners pass a semihosting
 * logger; a board would pass a ring buffer or NULL). The non-volatile store is not implemented
 * here (nv_write/nv_read NULL: the application answers store/load with PORT_E_NOSTORE); a board
 * port adds it on a flash page (erase, program the blob, then its header with a CRC last, so
 * that a reset mid-write leaves the old record valid).
 */
#ifndef CM_PORT_H
#define CM_PORT_H

#include "port.h"

typedef void (*cm_port_log_fn)(void *user, int level, const char *event, int32_t a, int32_t b);

/* Fills *p; log may be NULL. */
void cm_port_make(port_t *p, cm_port_log_fn log);

#endif /* CM_PORT_H */
