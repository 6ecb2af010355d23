/*
 * host_port.h - cpgwalk-fw's pieces share this: the process's state (host_t), its log line and
 * clock, and port.h (firmware/port/port.h) implemented for Linux (host_port.c; the store's two
 * functions are host_store.c's).
 *
 * The program's files, one job each:
 *   host_main.c   main(): options -> controller and CANopen master -> bus -> signals -> a loop -> summary
 *   host_cli.c    the command line (host_cli.h)
 *   host_port.c   port.h on Linux: monotonic clock, CAN transmit, log lines on stderr
 *   host_store.c  port.h's non-volatile store: parameter files, checked against the controller (host_store.h)
 *   host_run.c    the lockstep and the real-time loop (host_run.h)
 *   host_nv.c     the parameter files themselves (host_nv.h)
 *   host_bus.c, udp_wire.c   the transports (host_bus.h, udp_wire.h)
 */
#ifndef HOST_PORT_H
#define HOST_PORT_H

#include <signal.h>
#include <stdint.h>
#include <time.h>

#include "co_master.h"
#include "ctrl_app.h"
#include "host_bus.h"
#include "port.h"

#define HOST_PROG "cpgwalk-fw"
/* exit status */
#define HOST_EXIT_USAGE 2 /* bad usage or configuration */
#define HOST_EXIT_PEER 3  /* peer missing or lost (lockstep), or the CANopen boot failed */
#define HOST_EXIT_BUS 4   /* bus error */

typedef struct {
    host_bus_t bus;
    co_master_t *co;  /* the CANopen master (boot, heartbeat consumer, recoveries) */
    uint32_t recovering; /* bit j: servo j's recovery runs */
    const char *nv_dir;
    const ctrl_t *ctrl; /* a parameter file is checked against its CPG when read */
    int verbose;
    uint64_t tick_no; /* for log lines */
    uint32_t tx_fail_logged;
    const volatile sig_atomic_t *stop; /* set (to the signal number) by SIGINT/SIGTERM: end the loop */
} host_t;

/* One line on stderr: "cpgwalk-fw: LEVEL: text". */
#if defined(__GNUC__)
__attribute__((format(printf, 2, 3)))
#endif
void host_say(const char *level, const char *fmt, ...);
/* CLOCK_MONOTONIC in ns, and back to a timespec. */
int64_t host_now_ns(void);
struct timespec host_ts_of(int64_t ns);
/* port.h for h: every function set (the store's from host_store.c). */
void host_port_init(port_t *port, host_t *h);

#endif /* HOST_PORT_H */
