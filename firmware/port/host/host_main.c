/*
 * host_main.c - cpgwalk-fw, the controller firmware as a Linux process.
 *
 *   cpgwalk-fw [--bus socketcan|udp] [--channel NAME] [--lockstep] [options]   (see --help)
 *
 * main() wires the pieces (host_port.h lists the files): the options (host_cli.c), the CANopen
 * master and the controller application with port.h for Linux (host_port.c, host_store.c), the
 * bus (host_bus.c), the signals, then one of the two loops (host_run.c), then the summary line.
 *
 * Real time (default): the controller is the SYNC producer; if the servos stop answering, the
 * application's watchdog holds the posture and sends EMCY; the process keeps running, as a
 * controller on a robot would. Lockstep (--lockstep): the simulator side is the SYNC producer and
 * owns time (host_run.h). Before either loop the CANopen master (firmware/canopen) boots the
 * drives: NMT reset, boot-ups, SDO configuration, CiA 402 enable, NMT start (--canopen-boot); a
 * failed boot is one error line and exit status 3.
 *
 * Logs go to stderr, one line each. SIGINT/SIGTERM end the run cleanly (status 0) with a summary.
 * Exit status: 0 done, 2 bad usage/configuration, 3 peer missing or lost (or the boot failed), 4 bus error.
 */
#define _GNU_SOURCE
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "co_master.h"
#include "ctrl_app.h"
#include "host_bus.h"
#include "host_cli.h"
#include "host_port.h"
#include "host_run.h"
#include "host_store.h"
#include "port.h"
#include "proto.h"

static volatile sig_atomic_t g_stop; /* the one global: a signal handler needs it */

static void on_signal(int sig) { g_stop = sig; }

int main(int argc, char **argv)
{
    static ctrl_t ctrl; /* static storage, as on the target: no heap */
    static co_master_t co;
    static host_t host;
    co_node_table_t nodes;
    host_opts_t o;
    port_t port;
    host_run_stats_t rs;
    struct sigaction sa;
    char err[256];
    int rc, status;

    rc = host_cli_parse(argc, argv, &o);
    if (rc == HOST_CLI_HELP) {
        host_cli_usage(stdout);
        return 0;
    }
    if (rc != HOST_CLI_OK)
        return HOST_EXIT_USAGE;
    host.nv_dir = o.nv_dir;
    host.verbose = o.verbose;
    host.stop = &g_stop;
    host_port_init(&port, &host);

    co_default_nodes(&nodes);
    {
        unsigned j;
        /* units per 1e-4 rad in Q16: N / 10000 * 65536, to nearest */
        const int64_t q16 = ((int64_t)o.units_per_rad * 65536 + 5000) / 10000;
        for (j = 0u; j < PROTO_N_SERVOS; j++)
            if ((o.std_mask >> j) & 1u) {
                nodes.node[j].profile = CO_PDO_STANDARD;
                nodes.node[j].pos_per_e4_q16 = (int32_t)(q16 < 1 ? 1 : q16 > (1 << 30) ? (1 << 30) : q16);
            }
    }
    if (co_init(&co, &o.co, &nodes, &port) != CO_OK) {
        host_say("error", "CANopen master configuration refused: check --sdo-timeout-ms/--bootup-timeout-ms");
        return HOST_EXIT_USAGE;
    }
    host.co = &co;
    rc = ctrl_init(&ctrl, &o.cfg, &port);
    if (rc != CTRL_OK) {
        host_say("error", "controller configuration refused (code %d): check --joints/--tick-ms/--layout", rc);
        return HOST_EXIT_USAGE;
    }
    host.ctrl = &ctrl;
    if (o.learn && ctrl_command(&ctrl, PROTO_CMD_LEARN, 0u) != CTRL_OK)
        return HOST_EXIT_USAGE;
    if (o.load_slot >= 0) {
        /* checked here first, so a refusal is the one line that says why (and nothing else) */
        if (host_store_load(&host, (unsigned)o.load_slot, (uint8_t *)&ctrl.params, (uint32_t)sizeof ctrl.params,
                      "option --load") != PORT_OK)
            return HOST_EXIT_USAGE;
        if (ctrl_command(&ctrl, PROTO_CMD_LOAD, (uint8_t)o.load_slot) != CTRL_OK ||
            ctrl_command(&ctrl, PROTO_CMD_FREE_RUN, 0u) != CTRL_OK) {
            host_say("error", "option --load: cannot load learned parameters from slot %d of %s", o.load_slot, o.nv_dir);
            return HOST_EXIT_USAGE;
        }
    }
    rc = o.bus_kind == HOST_BUS_UDP ? host_bus_open_udp(&host.bus, o.channel, o.udp_port, err, sizeof err)
                                    : host_bus_open_socketcan(&host.bus, o.channel, err, sizeof err);
    if (rc < 0) {
        host_say("error", "%s", err);
        return HOST_EXIT_BUS;
    }

    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal; /* no SA_RESTART: ppoll/clock_nanosleep return EINTR */
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);

    host_say("info", "%s on %s %s%s, tick %u ms, %u CPG joints, watchdog %u ticks",
        o.lockstep ? "lockstep" : "real time", o.bus_kind == HOST_BUS_UDP ? "udp" : "socketcan",
        o.channel, o.bus_kind == HOST_BUS_UDP ? " (loopback, TTL 0)" : "",
        (unsigned)(o.cfg.tick_us / 1000u), (unsigned)o.cfg.n_joints, (unsigned)o.cfg.watchdog_ticks);
    ctrl_boot(&ctrl);
    (void)co_start(&co); /* NMT reset communication (or, --canopen-boot none, NMT start) */
    memset(&rs, 0, sizeof rs);
    status = o.lockstep ? host_run_lockstep(&host, &ctrl, &o, &rs) : host_run_realtime(&host, &ctrl, &o, &rs);
    if (g_stop)
        host_say("info", "stopped by %s", g_stop == SIGINT ? "SIGINT" : "SIGTERM");
    host_say("info",
        "summary: ticks=%ld rx=%lu malformed=%lu lost=%lu duplicate=%lu foreign=%lu emcy_rx=%lu "
        "tx_errors=%lu watchdog_trips=%lu commands=%lu commands_failed=%lu refused_state=%lu "
        "refused_unlearned=%lu refused_stale=%lu refused_arg=%lu refused_queue=%lu overruns=%llu "
        "max_late_us=%lld wire_errors=%lu own_dropped=%lu",
        rs.ticks, (unsigned long)ctrl.n.rx_frames, (unsigned long)ctrl.n.rx_malformed,
        (unsigned long)ctrl.n.rx_lost, (unsigned long)ctrl.n.rx_duplicate,
        (unsigned long)ctrl.n.rx_foreign, (unsigned long)ctrl.n.emcy_rx,
        (unsigned long)ctrl.n.tx_errors, (unsigned long)ctrl.n.watchdog_trips,
        (unsigned long)ctrl.n.commands, (unsigned long)ctrl.n.commands_failed,
        (unsigned long)ctrl.n.refused[0], (unsigned long)ctrl.n.refused[1], (unsigned long)ctrl.n.refused[2],
        (unsigned long)ctrl.n.refused[3], (unsigned long)ctrl.n.refused[4],
        (unsigned long long)rs.overruns, (long long)(rs.max_late_ns / 1000),
        (unsigned long)host.bus.wire_errors, (unsigned long)host.bus.own_dropped);
    host_bus_close(&host.bus);
    return status;
}
