/*
 * host_run.h - cpgwalk-fw's two main loops, after the CANopen master has been started (co_start).
 *
 * Lockstep (--lockstep): the simulator side is the SYNC producer and owns time; the controller
 * ticks once per new SYNC and answers with its frames, STATUS last. Before the first SYNC it
 * sends a pre-operational heartbeat every 100 ms; no SYNC within --connect-timeout-ms, or none for
 * --peer-timeout-ms after the first: a one-line error and HOST_EXIT_PEER. A repeated SYNC gets the
 * same answer again (no second tick). Nothing here measures wall time into the controller: the
 * same SYNC stream gives the same frames. The CANopen boot is served by the simulator before SYNC 1.
 *
 * Real time (default): the CANopen boot first (bounded by its timeouts), then the controller is
 * the SYNC producer: it ticks at absolute deadlines (clock_nanosleep on CLOCK_MONOTONIC, no drift)
 * and transmits SYNC after each tick's targets; missed periods are counted (overruns) and skipped.
 *
 * Both return 0 (done: --ticks reached or *h->stop set), HOST_EXIT_PEER or HOST_EXIT_BUS.
 */
#ifndef HOST_RUN_H
#define HOST_RUN_H

#include <stdint.h>

#include "host_cli.h"
#include "host_port.h"

typedef struct {
    long ticks;
    uint64_t overruns;
    int64_t max_late_ns;
} host_run_stats_t;

int host_run_lockstep(host_t *h, ctrl_t *c, const host_opts_t *o, host_run_stats_t *rs);
int host_run_realtime(host_t *h, ctrl_t *c, const host_opts_t *o, host_run_stats_t *rs);

#endif /* HOST_RUN_H */
