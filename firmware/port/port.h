/*
 * port.h - the platform interface of the cpgwalk controller application (firmware/app).
 *
 * The application never calls the OS: time, CAN transmit, logging and the non-volatile store for
 * learned parameters are injected as this table of functions. port/host implements it on Linux
 * (SocketCAN or python-can's UDP multicast wire format); port/cortex-m would implement it on a
 * microcontroller (CAN peripheral, SysTick, flash page). Receive is not here: the platform's
 * main loop pulls frames from its bus and hands them to ctrl_on_frame(), and calls ctrl_tick()
 * at each SYNC - so the application has no blocking call and no thread.
 *
 * Every function may be NULL except can_tx; the application then does without (no log, no store).
 */
#ifndef PORT_H
#define PORT_H

#include <stdint.h>
#include "proto_frame.h"

#ifdef __cplusplus
extern "C" {
#endif

#define PORT_OK 0
#define PORT_E_IO (-1)      /* transmit/store failed (the application counts it and goes on) */
#define PORT_E_NOSTORE (-2) /* no non-volatile store configured */
#define PORT_E_SIZE (-3)    /* stored blob has the wrong size */

#define PORT_LOG_DEBUG 0
#define PORT_LOG_INFO 1
#define PORT_LOG_WARN 2
#define PORT_LOG_ERROR 3

typedef struct {
    void *user; /* handed back to every call */
    /* monotonic time in microseconds (used for nothing that decides a tick's result) */
    uint64_t (*now_us)(void *user);
    /* queue one frame for transmission; PORT_OK or PORT_E_IO */
    int (*can_tx)(void *user, const proto_frame_t *f);
    /* one log event: a constant text naming what a and b are, and two values */
    void (*log)(void *user, int level, const char *event, int32_t a, int32_t b);
    /* non-volatile store of `len` bytes in slot 0..3, atomic (all or nothing) */
    int (*nv_write)(void *user, unsigned slot, const uint8_t *data, uint32_t len);
    /* reads exactly `len` bytes of slot; PORT_E_SIZE when the stored size differs. A port may also
     * check the contents and return the check's own (negative) code, e.g. the host port's
     * cpg_check_params reasons (CPG_E_BLOB*, all below the PORT_E_* codes) */
    int (*nv_read)(void *user, unsigned slot, uint8_t *data, uint32_t len);
} port_t;

#ifdef __cplusplus
}
#endif
#endif /* PORT_H */
