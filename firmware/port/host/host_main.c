/*
 * host_main.c - cpgwalk-fw, the controller firmware as a Linux process.
 *
 *   cpgwalk-fw [--bus socketcan|udp] [--channel NAME] [--lockstep] [options]   (see --help)
 *
 * Real time (default): the controller is the SYNC producer; it ticks at absolute deadlines
 * (clock_nanosleep on CLOCK_MONOTONIC, no drift) and transmits SYNC after each tick's targets.
 * If the servos stop answering, the application's watchdog holds the posture and sends EMCY; the
 * process keeps running, as a controller on a robot would.
 *
 * Lockstep (--lockstep): the simulator side is the SYNC producer and owns time; the controller
 * ticks once per new SYNC and answers with its frames, STATUS last. Before the first SYNC it
 * sends its boot-up message and a pre-operational heartbeat every 100 ms; no SYNC within
 * --connect-timeout-ms, or none for --peer-timeout-ms after the first: a one-line error and exit
 * status 3. A repeated SYNC gets the same answer again (no second tick). Nothing here measures
 * wall time into the controller: the same SYNC stream gives the same frames.
 *
 * Logs go to stderr, one line each. SIGINT/SIGTERM end the run cleanly (status 0) with a summary.
 * Before either loop the CANopen master (firmware/canopen) boots the drives: NMT reset, boot-ups,
 * SDO configuration, CiA 402 enable, NMT start (--canopen-boot); in lockstep the simulator serves
 * it before SYNC 1. A failed boot is one error line and exit status 3.
 *
 * Exit status: 0 done, 2 bad usage/configuration, 3 peer missing or lost (or the boot failed), 4 bus error.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <getopt.h>
#include <limits.h>
#include <poll.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "co_master.h"
#include "ctrl_app.h"
#include "host_bus.h"
#include "host_nv.h"
#include "port.h"
#include "proto.h"

#define PROG "cpgwalk-fw"
#define EXIT_USAGE 2
#define EXIT_PEER 3
#define EXIT_BUS 4
#define PREOP_HB_NS 100000000LL

static volatile sig_atomic_t g_stop; /* the one global: a signal handler needs it */

static void on_signal(int sig) { g_stop = sig; }

typedef struct {
    host_bus_t bus;
    co_master_t *co;  /* the CANopen master (boot, heartbeat consumer, recoveries) */
    uint32_t recovering; /* bit j: servo j's recovery runs */
    const char *nv_dir;
    const ctrl_t *ctrl; /* a parameter file is checked against its CPG when read */
    int verbose;
    uint64_t tick_no; /* for log lines */
    uint32_t tx_fail_logged;
} host_t;

static int64_t now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

static struct timespec ts_of(int64_t ns)
{
    struct timespec ts;
    ts.tv_sec = (time_t)(ns / 1000000000LL);
    ts.tv_nsec = (long)(ns % 1000000000LL);
    return ts;
}

static void say(const char *level, const char *fmt, ...)
{
    va_list ap;
    char line[512];
    va_start(ap, fmt);
    vsnprintf(line, sizeof line, fmt, ap);
    va_end(ap);
    fprintf(stderr, PROG ": %s: %s\n", level, line);
}

/* ---- port.h for the host ---- */
static uint64_t port_now_us(void *user)
{
    (void)user;
    return (uint64_t)(now_ns() / 1000);
}

static int port_can_tx(void *user, const proto_frame_t *f)
{
    host_t *h = (host_t *)user;
    proto_frame_t w;
    if (h->co != NULL && co_pdo_to_wire(h->co, f, &w))
        f = &w; /* a drive on the standard profile: controlword + target position */
    if (host_bus_send(&h->bus, f) == 0)
        return PORT_OK;
    if (h->tx_fail_logged++ < 5u)
        say("warn", "transmit of id 0x%03X failed: %s", (unsigned)f->id, strerror(errno));
    return PORT_E_IO;
}

static void port_log(void *user, int level, const char *event, int32_t a, int32_t b)
{
    host_t *h = (host_t *)user;
    static const char *const names[] = {"debug", "info", "warn", "error"};
    if (level < PORT_LOG_INFO && !h->verbose)
        return;
    say(names[level & 3], "tick %llu: %s: a=%ld b=%ld", (unsigned long long)h->tick_no, event,
        (long)a, (long)b);
}

/* atomic store: a temporary file, fsync, rename over the old one (host_nv.c) */
static int port_nv_write(void *user, unsigned slot, const uint8_t *data, uint32_t len)
{
    host_t *h = (host_t *)user;
    char dst[PATH_MAX], err[PATH_MAX + 200];
    if (h->nv_dir == NULL)
        return PORT_E_NOSTORE;
    if (slot > 3u || host_nv_path(h->nv_dir, slot, "", dst, sizeof dst) != HOST_NV_OK)
        return PORT_E_IO;
    if (host_nv_write_file(dst, data, len, err, sizeof err) != HOST_NV_OK) {
        say("error", "store: %s", err);
        return PORT_E_IO;
    }
    say("info", "stored learned parameters in %s (%u bytes)", dst, (unsigned)len);
    return PORT_OK;
}

/* Reads slot's file and checks its contents against the controller (cpg_check_params, so the
 * reason is said in words with the file's name): one line `load: FILE: reason` on refusal.
 * Returns PORT_OK, PORT_E_IO/PORT_E_SIZE (the file), or the CPG_E_BLOB* reason (below every
 * PORT_E_* code, so the application's log tells them apart). */
static int load_file(const host_t *h, unsigned slot, uint8_t *data, uint32_t len, const char *who)
{
    char src[PATH_MAX], err[PATH_MAX + 200];
    int rc;
    if (host_nv_path(h->nv_dir, slot, "", src, sizeof src) != HOST_NV_OK) {
        say("error", "%s: the path of slot %u under %s is too long", who, slot, h->nv_dir);
        return PORT_E_IO;
    }
    rc = host_nv_read_file(src, data, len, err, sizeof err);
    if (rc != HOST_NV_OK) {
        say("error", "%s: %s", who, err);
        return rc == HOST_NV_E_SIZE ? PORT_E_SIZE : PORT_E_IO;
    }
    if (h->ctrl != NULL && len == (uint32_t)sizeof(cpg_params_t)) {
        static cpg_params_t p; /* aligned copy; static: 1.6 kB off the stack */
        int index;
        memcpy(&p, data, sizeof p);
        rc = cpg_check_params(&h->ctrl->cpg, &p, &index);
        if (rc != CPG_OK) {
            const char *name = NULL;
            char where[64] = "";
            if (index >= 0 && (rc == CPG_E_BLOB_PATTERN || rc == CPG_E_BLOB_RANGE))
                name = proto_joint_name(h->ctrl->cfg.joint[index]);
            if (name != NULL)
                snprintf(where, sizeof where, " (joint %s)", name);
            else if (index >= 0)
                snprintf(where, sizeof where, " (%s %d)",
                         rc == CPG_E_BLOB_UNUSED ? "entry" : "oscillator", index);
            say("error", "%s: %s: refused: %s%s", who, src, cpg_strerror(rc), where);
            return rc;
        }
    }
    return PORT_OK;
}

static int port_nv_read(void *user, unsigned slot, uint8_t *data, uint32_t len)
{
    host_t *h = (host_t *)user;
    if (h->nv_dir == NULL)
        return PORT_E_NOSTORE;
    if (slot > 3u)
        return PORT_E_IO;
    return load_file(h, slot, data, len, "load");
}

/* ---- options ---- */
typedef struct {
    int bus_kind;
    const char *channel;
    unsigned udp_port;
    int lockstep;
    long ticks;
    long peer_timeout_ms, connect_timeout_ms;
    int learn;
    int load_slot;
    int verbose;
    const char *nv_dir;
    ctrl_config_t cfg;
    co_config_t co;
    long hb_consumer_ms;
    uint32_t std_mask;       /* bit j: servo j on the standard PDO profile */
    long units_per_rad;      /* their position units per rad */
} opts_t;

static void usage(FILE *to)
{
    fprintf(to,
        "usage: " PROG " [options]\n"
        "The cpgwalk controller (CPG firmware) on a CAN bus, as a host process.\n\n"
        "  --bus socketcan|udp      transport (default socketcan)\n"
        "  --channel NAME           SocketCAN interface (default vcan0) or IPv4 multicast group\n"
        "                           of python-can's udp_multicast bus (default " HOST_BUS_UDP_GROUP ")\n"
        "  --port N                 UDP port (default %u)\n"
        "  --lockstep               tick on the simulator's SYNC instead of the real-time clock\n"
        "  --tick-ms N              controller tick, 1..100 ms (default 20)\n"
        "  --ticks N                stop after N ticks (default 0: until SIGINT/SIGTERM)\n"
        "  --peer-timeout-ms N      lockstep: no SYNC for N ms after the first = peer lost (default 1000)\n"
        "  --connect-timeout-ms N   lockstep: no first SYNC within N ms = no peer (default 10000)\n"
        "  --joints LIST            joints the CPG drives, comma separated SimSpark names\n"
        "                           (default rlj3,rlj4,rlj5,llj3,llj4,llj5)\n"
        "  --rhythm NAME            joint whose teacher sets the rhythm (default: the first)\n"
        "  --layout two-layer|per-joint   CPG layout (default two-layer)\n"
        "  --watch all|none|LIST    servos whose state frames the watchdog watches (default all)\n"
        "  --watchdog-ticks N       ticks without servo state before the posture is held (default 3)\n"
        "  --heartbeat-ticks N      controller heartbeat period in ticks, 0 = off (default 50)\n"
        "  --stop-ramp-ticks N      CTRL_CMD stop blends to the home posture over N ticks, 0 = stop\n"
        "                           where it is (default 250)\n"
        "  --nv-dir DIR             where store/load commands keep learned parameters\n"
        "  --learn                  start learning at once (otherwise wait for CTRL_CMD learn)\n"
        "  --load SLOT              load learned parameters from --nv-dir slot 0..3 and free-run\n"
        "  --heading-reflex GAIN,GAIN_I,U_MAX   turn a foot out on rlj1/llj1 against the heading\n"
        "                           integrated from IMU_GYRO z (teachers/heading.py): gains in\n"
        "                           rad/rad and rad/(rad s), 0..64, largest toe-out U_MAX 0..0.5 rad,\n"
        "                           decimal numbers, e.g. 0.5,0.5,0.1 (default off)\n"
        "  --canopen-boot full|enable|none   start-up of the drives (firmware/canopen/README.md): full =\n"
        "                           NMT reset, boot-up wait, SDO configuration read back, CiA 402\n"
        "                           enable, NMT start (default); enable = without the configuration\n"
        "                           (drives that stored it); none = drives already enabled (a restart)\n"
        "  --sdo-timeout-ms N       one SDO transfer, 1..10000 ms (default 100; 2 retries)\n"
        "  --bootup-timeout-ms N    NMT reset -> all boot-ups, per try (default 1000; 3 more tries)\n"
        "  --drive-heartbeat-ms N   heartbeat time written to each drive's 0x1017 (default 1000)\n"
        "  --heartbeat-consumer-ms N  a drive heartbeat missing this long = drive lost: posture held,\n"
        "                           EMCY 0x8130 (default 1.5 x --drive-heartbeat-ms)\n"
        "  --no-drive-fault-hold    a drive's fault bit does not hold the posture (default: it does)\n"
        "  --standard-pdo all|none|LIST  drives mapped with CiA 402's own objects (controlword +\n"
        "                           target position, statusword + position actual) instead of the\n"
        "                           DBC's compact PDOs: commercial drives (real time only; default none)\n"
        "  --position-units-per-rad N   their position units per rad, integer (default 10000: 1e-4 rad;\n"
        "                           a 16384-count encoder on the joint: 2608)\n"
        "  -v, --verbose            debug log lines\n"
        "  -h, --help               this text\n"
        "Exit status: 0 done, 2 bad usage, 3 peer missing or lost (lockstep) or CANopen boot failed, 4 bus error.\n",
        HOST_BUS_UDP_PORT);
}

static int parse_long(const char *opt, const char *s, long lo, long hi, long *out)
{
    char *end;
    long v;
    errno = 0;
    v = strtol(s, &end, 10);
    if (errno != 0 || end == s || *end != '\0' || v < lo || v > hi) {
        say("error", "option %s: '%s' is not an integer in %ld..%ld", opt, s, lo, hi);
        return -1;
    }
    *out = v;
    return 0;
}

/* A non-negative decimal number ("0.5", ".5", "2", "1e-05": what Python's %g writes) to fixed
 * point with `frac` fraction bits, rounded to nearest, without floating point: the digits are an
 * integer mantissa times a power of ten. Returns 0 and *out, or -1 when s is not such a number
 * or exceeds max_fixed (> 0). */
static int decimal_to_fixed(const char *s, unsigned frac, int32_t max_fixed, int32_t *out)
{
    const uint64_t max_int = ((uint64_t)max_fixed >> frac) + 1u; /* an integer value above: too big */
    uint64_t mant = 0u, num, den = 1u;
    int exp10 = 0, digits = 0, sig = 0, point = 0, eneg = 0, e = 0;
    const char *p = s;
    for (;; p++) {
        if (*p >= '0' && *p <= '9') {
            digits++;
            if (sig < 10) { /* 10 significant digits (< 2^34): far below the Q7.24 / Q4.27 LSB */
                if (mant != 0u || *p != '0')
                    sig++;
                mant = mant * 10u + (uint64_t)(*p - '0');
                if (point)
                    exp10--;
            } else if (!point) {
                exp10++; /* an integer digit beyond the kept ones */
            }
        } else if (*p == '.' && !point) {
            point = 1;
        } else {
            break;
        }
    }
    if (digits == 0)
        return -1;
    if (*p == 'e' || *p == 'E') {
        p++;
        if (*p == '+' || *p == '-')
            eneg = *p++ == '-';
        if (*p < '0' || *p > '9')
            return -1;
        for (; *p >= '0' && *p <= '9'; p++)
            if (e < 1000)
                e = e * 10 + (*p - '0');
        exp10 += eneg ? -e : e;
    }
    if (*p != '\0')
        return -1;
    /* value = mant * 10^exp10 */
    if (exp10 >= 0) {
        for (; exp10 > 0 && mant != 0u; exp10--) {
            if (mant > max_int)
                return -1;
            mant *= 10u;
        }
        if (mant > max_int)
            return -1;
        num = mant << frac; /* <= 65 * 2^27 */
    } else {
        num = mant << frac; /* mant < 10^10 < 2^34: < 2^61 */
        for (; exp10 < 0; exp10++) {
            if (den >= 10000000000000000000ull) { /* 10^19 > 4 num: rounds to 0 */
                num = 0u;
                den = 1u;
                break;
            }
            den *= 10u;
        }
    }
    num = (num + den / 2u) / den; /* host code: a 64-bit division is fine here */
    if (num > (uint64_t)max_fixed)
        return -1;
    *out = (int32_t)num;
    return 0;
}

/* --heading-reflex GAIN,GAIN_I,U_MAX -> cfg->hdg */
static int parse_heading(const char *opt, const char *s, ctrl_hdg_config_t *h)
{
    static const char *const names[3] = {"GAIN", "GAIN_I", "U_MAX"};
    char buf[128], *part[3], *comma;
    int32_t v[3];
    unsigned k;
    if (strlen(s) >= sizeof buf) {
        say("error", "option %s: '%s' is too long", opt, s);
        return -1;
    }
    strcpy(buf, s);
    part[0] = buf;
    for (k = 1u; k < 3u; k++) {
        comma = strchr(part[k - 1u], ',');
        if (comma == NULL)
            break;
        *comma = '\0';
        part[k] = comma + 1;
    }
    if (k < 3u || strchr(part[2], ',') != NULL) {
        say("error", "option %s: '%s' is not GAIN,GAIN_I,U_MAX (three decimal numbers, e.g. 0.5,0.5,0.1)", opt, s);
        return -1;
    }
    for (k = 0u; k < 3u; k++) {
        const int is_u = k == 2u;
        if (decimal_to_fixed(part[k], is_u ? 27u : 24u, is_u ? HDG_U_MAX_MAX_Q27 : HDG_GAIN_MAX_Q24, &v[k]) < 0) {
            say("error", "option %s: %s '%s' is not a decimal number in %s", opt, names[k], part[k],
                is_u ? "0..0.5 (rad)" : "0..64");
            return -1;
        }
    }
    h->gain_q24 = v[0];
    h->gain_i_q24 = v[1];
    h->u_max_q27 = v[2];
    return 0;
}

/* comma-separated joint names -> canonical indices; returns the count or -1 */
static int parse_joints(const char *opt, const char *s, uint8_t *out, unsigned max)
{
    char buf[256], *tok, *save = NULL;
    unsigned n = 0u, k;
    if (strlen(s) >= sizeof buf) {
        say("error", "option %s: list too long", opt);
        return -1;
    }
    strcpy(buf, s);
    for (tok = strtok_r(buf, ",", &save); tok != NULL; tok = strtok_r(NULL, ",", &save)) {
        int j = proto_joint_index(tok);
        if (j < 0) {
            say("error", "option %s: unknown joint '%s' (SimSpark names hj1 hj2 raj1-4 laj1-4 rlj1-6 llj1-6)", opt, tok);
            return -1;
        }
        for (k = 0u; k < n; k++)
            if (out[k] == (uint8_t)j) {
                say("error", "option %s: joint '%s' given twice", opt, tok);
                return -1;
            }
        if (n >= max) {
            say("error", "option %s: more than %u joints", opt, max);
            return -1;
        }
        out[n++] = (uint8_t)j;
    }
    if (n == 0u) {
        say("error", "option %s: no joint given", opt);
        return -1;
    }
    return (int)n;
}

static int parse_opts(int argc, char **argv, opts_t *o)
{
    enum { O_BUS = 256, O_CHANNEL, O_PORT, O_LOCKSTEP, O_TICK, O_TICKS, O_PEER, O_CONNECT,
           O_JOINTS, O_RHYTHM, O_LAYOUT, O_WATCH, O_WDT, O_STOP_RAMP, O_HB, O_NV, O_LEARN, O_LOAD, O_HEADING,
           O_CO_BOOT, O_SDO_TMO, O_BOOT_TMO, O_DRIVE_HB, O_HB_CONS, O_NO_FAULT_HOLD, O_STD_PDO, O_UNITS };
    static const struct option longs[] = {
        {"bus", required_argument, 0, O_BUS}, {"channel", required_argument, 0, O_CHANNEL},
        {"port", required_argument, 0, O_PORT}, {"lockstep", no_argument, 0, O_LOCKSTEP},
        {"tick-ms", required_argument, 0, O_TICK}, {"ticks", required_argument, 0, O_TICKS},
        {"peer-timeout-ms", required_argument, 0, O_PEER},
        {"connect-timeout-ms", required_argument, 0, O_CONNECT},
        {"joints", required_argument, 0, O_JOINTS}, {"rhythm", required_argument, 0, O_RHYTHM},
        {"layout", required_argument, 0, O_LAYOUT}, {"watch", required_argument, 0, O_WATCH},
        {"watchdog-ticks", required_argument, 0, O_WDT},
        {"stop-ramp-ticks", required_argument, 0, O_STOP_RAMP},
        {"heartbeat-ticks", required_argument, 0, O_HB}, {"nv-dir", required_argument, 0, O_NV},
        {"learn", no_argument, 0, O_LEARN}, {"load", required_argument, 0, O_LOAD},
        {"heading-reflex", required_argument, 0, O_HEADING},
        {"canopen-boot", required_argument, 0, O_CO_BOOT}, {"sdo-timeout-ms", required_argument, 0, O_SDO_TMO},
        {"bootup-timeout-ms", required_argument, 0, O_BOOT_TMO},
        {"drive-heartbeat-ms", required_argument, 0, O_DRIVE_HB},
        {"heartbeat-consumer-ms", required_argument, 0, O_HB_CONS},
        {"no-drive-fault-hold", no_argument, 0, O_NO_FAULT_HOLD},
        {"standard-pdo", required_argument, 0, O_STD_PDO},
        {"position-units-per-rad", required_argument, 0, O_UNITS},
        {"verbose", no_argument, 0, 'v'}, {"help", no_argument, 0, 'h'}, {0, 0, 0, 0}};
    const char *rhythm = NULL;
    long v;
    int c, n;
    uint8_t list[PROTO_N_SERVOS];

    memset(o, 0, sizeof *o);
    o->bus_kind = HOST_BUS_SOCKETCAN;
    o->udp_port = HOST_BUS_UDP_PORT;
    o->peer_timeout_ms = 1000;
    o->connect_timeout_ms = 10000;
    o->load_slot = -1;
    o->units_per_rad = 10000;
    ctrl_default_config(&o->cfg);
    co_default_config(&o->co);
    o->cfg.drive_fault_hold = 1u;
    opterr = 0;
    while ((c = getopt_long(argc, argv, "vh", longs, NULL)) != -1) {
        switch (c) {
        case O_BUS:
            if (strcmp(optarg, "socketcan") == 0)
                o->bus_kind = HOST_BUS_SOCKETCAN;
            else if (strcmp(optarg, "udp") == 0)
                o->bus_kind = HOST_BUS_UDP;
            else {
                say("error", "option --bus: '%s' is not socketcan or udp", optarg);
                return -1;
            }
            break;
        case O_CHANNEL: o->channel = optarg; break;
        case O_PORT:
            if (parse_long("--port", optarg, 1, 65535, &v) < 0) return -1;
            o->udp_port = (unsigned)v;
            break;
        case O_LOCKSTEP: o->lockstep = 1; break;
        case O_TICK:
            if (parse_long("--tick-ms", optarg, 1, 100, &v) < 0) return -1;
            o->cfg.tick_us = (uint32_t)v * 1000u;
            break;
        case O_TICKS:
            if (parse_long("--ticks", optarg, 0, LONG_MAX, &v) < 0) return -1;
            o->ticks = v;
            break;
        case O_PEER:
            if (parse_long("--peer-timeout-ms", optarg, 10, 600000, &v) < 0) return -1;
            o->peer_timeout_ms = v;
            break;
        case O_CONNECT:
            if (parse_long("--connect-timeout-ms", optarg, 10, 600000, &v) < 0) return -1;
            o->connect_timeout_ms = v;
            break;
        case O_JOINTS:
            n = parse_joints("--joints", optarg, o->cfg.joint, CPG_MAX_JOINTS < PROTO_N_SERVOS ? CPG_MAX_JOINTS : PROTO_N_SERVOS);
            if (n < 0) return -1;
            o->cfg.n_joints = (uint8_t)n;
            break;
        case O_RHYTHM: rhythm = optarg; break;
        case O_LAYOUT:
            if (strcmp(optarg, "two-layer") == 0)
                o->cfg.layout = (uint8_t)CPG_LAYOUT_TWO_LAYER;
            else if (strcmp(optarg, "per-joint") == 0)
                o->cfg.layout = (uint8_t)CPG_LAYOUT_PER_JOINT;
            else {
                say("error", "option --layout: '%s' is not two-layer or per-joint", optarg);
                return -1;
            }
            break;
        case O_WATCH:
            if (strcmp(optarg, "all") == 0)
                o->cfg.watch_mask = (1u << PROTO_N_SERVOS) - 1u;
            else if (strcmp(optarg, "none") == 0)
                o->cfg.watch_mask = 0u;
            else {
                int k;
                n = parse_joints("--watch", optarg, list, PROTO_N_SERVOS);
                if (n < 0) return -1;
                o->cfg.watch_mask = 0u;
                for (k = 0; k < n; k++)
                    o->cfg.watch_mask |= 1u << list[k];
            }
            break;
        case O_WDT:
            if (parse_long("--watchdog-ticks", optarg, 1, 1000, &v) < 0) return -1;
            o->cfg.watchdog_ticks = (uint16_t)v;
            break;
        case O_STOP_RAMP:
            if (parse_long("--stop-ramp-ticks", optarg, 0, 1000, &v) < 0) return -1;
            o->cfg.stop_ramp_ticks = (uint16_t)v;
            break;
        case O_HB:
            if (parse_long("--heartbeat-ticks", optarg, 0, 65535, &v) < 0) return -1;
            o->cfg.heartbeat_ticks = (uint16_t)v;
            break;
        case O_NV: o->nv_dir = optarg; break;
        case O_LEARN: o->learn = 1; break;
        case O_LOAD:
            if (parse_long("--load", optarg, 0, 3, &v) < 0) return -1;
            o->load_slot = (int)v;
            break;
        case O_HEADING:
            if (parse_heading("--heading-reflex", optarg, &o->cfg.hdg) < 0) return -1;
            break;
        case O_CO_BOOT:
            if (strcmp(optarg, "full") == 0)
                o->co.boot = CO_BOOT_FULL;
            else if (strcmp(optarg, "enable") == 0)
                o->co.boot = CO_BOOT_ENABLE;
            else if (strcmp(optarg, "none") == 0)
                o->co.boot = CO_BOOT_NONE;
            else {
                say("error", "option --canopen-boot: '%s' is not full, enable or none", optarg);
                return -1;
            }
            break;
        case O_SDO_TMO:
            if (parse_long("--sdo-timeout-ms", optarg, 1, 10000, &v) < 0) return -1;
            o->co.sdo_timeout_us = (uint32_t)v * 1000u;
            break;
        case O_BOOT_TMO:
            if (parse_long("--bootup-timeout-ms", optarg, 1, 60000, &v) < 0) return -1;
            o->co.bootup_timeout_us = (uint32_t)v * 1000u;
            break;
        case O_DRIVE_HB:
            if (parse_long("--drive-heartbeat-ms", optarg, 1, 65535, &v) < 0) return -1;
            o->co.heartbeat_ms = (uint16_t)v;
            break;
        case O_HB_CONS:
            if (parse_long("--heartbeat-consumer-ms", optarg, 1, 600000, &v) < 0) return -1;
            o->hb_consumer_ms = v;
            break;
        case O_NO_FAULT_HOLD: o->cfg.drive_fault_hold = 0u; break;
        case O_STD_PDO:
            if (strcmp(optarg, "all") == 0)
                o->std_mask = (1u << PROTO_N_SERVOS) - 1u;
            else if (strcmp(optarg, "none") == 0)
                o->std_mask = 0u;
            else {
                int k;
                n = parse_joints("--standard-pdo", optarg, list, PROTO_N_SERVOS);
                if (n < 0) return -1;
                o->std_mask = 0u;
                for (k = 0; k < n; k++)
                    o->std_mask |= 1u << list[k];
            }
            break;
        case O_UNITS:
            if (parse_long("--position-units-per-rad", optarg, 1, 100000000, &v) < 0) return -1;
            o->units_per_rad = v;
            break;
        case 'v': o->verbose = 1; break;
        case 'h': usage(stdout); exit(0);
        default:
            say("error", "unknown option or missing argument: %s (see --help)", argv[optind - 1]);
            return -1;
        }
    }
    if (optind < argc) {
        say("error", "unexpected argument '%s' (see --help)", argv[optind]);
        return -1;
    }
    if (o->channel == NULL)
        o->channel = o->bus_kind == HOST_BUS_UDP ? HOST_BUS_UDP_GROUP : "vcan0";
    if (rhythm != NULL) {
        int j = proto_joint_index(rhythm), k, found = -1;
        for (k = 0; k < o->cfg.n_joints; k++)
            if (o->cfg.joint[k] == (uint8_t)j)
                found = k;
        if (found < 0) {
            say("error", "option --rhythm: '%s' is not one of the --joints", rhythm);
            return -1;
        }
        o->cfg.rhythm_joint = (uint8_t)found;
    }
    if ((o->learn || o->load_slot >= 0) && (o->learn && o->load_slot >= 0)) {
        say("error", "options --learn and --load exclude each other");
        return -1;
    }
    if (o->load_slot >= 0 && o->nv_dir == NULL) {
        say("error", "option --load needs --nv-dir");
        return -1;
    }
    o->cfg.produce_sync = (uint8_t)(o->lockstep ? 0u : 1u);
    if (o->std_mask != 0u && o->lockstep) {
        say("error", "option --standard-pdo: real time only (lockstep needs the compact PDOs' SYNC echo)");
        return -1;
    }
    {   /* the heartbeat consumer counts ticks (deterministic in lockstep) */
        long ms = o->hb_consumer_ms > 0 ? o->hb_consumer_ms : (long)o->co.heartbeat_ms * 3L / 2L;
        long ticks = (ms * 1000L + (long)o->cfg.tick_us - 1L) / (long)o->cfg.tick_us;
        o->co.hb_consumer_ticks = (uint16_t)(ticks < 1L ? 1L : ticks > 65535L ? 65535L : ticks);
    }
    return 0;
}

/* ---- the loops ---- */
typedef struct {
    long ticks;
    uint64_t overruns;
    int64_t max_late_ns;
} run_stats_t;

/* the CANopen master around a tick: its heartbeat consumer before (a lost drive holds this
 * tick's posture), the recoveries a resume asked for after */
static void before_tick(host_t *h, ctrl_t *c)
{
    uint8_t node = 0u;
    while (co_tick(h->co, &node) == CO_EV_LOST)
        ctrl_drive_event(c, node, PROTO_EMCY_HEARTBEAT);
}

static void after_tick(host_t *h, ctrl_t *c)
{
    unsigned j;
    for (j = 0u; j < PROTO_N_SERVOS; j++) {
        const uint32_t bit = 1u << j;
        if ((c->recover_due & bit) && !(h->recovering & bit) && co_recover(h->co, (uint8_t)(j + 1u)) == CO_OK)
            h->recovering |= bit;
        if ((h->recovering & bit) && co_drive_ready(h->co, (uint8_t)(j + 1u))) {
            h->recovering &= ~bit;
            ctrl_drive_ok(c, (uint8_t)(j + 1u));
        }
    }
}

/* the master's one-line error, if its boot or a recovery failed; returns EXIT_PEER then */
static int co_failed(host_t *h, const char *channel)
{
    char line[200];
    if (co_result(h->co) == CO_OK)
        return 0;
    co_status(h->co, line, sizeof line);
    say("error", "canopen boot on %s: %s", channel, line);
    return EXIT_PEER;
}

static void boot_report(host_t *h)
{
    const co_master_t *m = h->co;
    say("info", "canopen: boot done in %llu us (%lu SDO transfers, %lu frames sent, %lu received, %lu SDO timeouts, %lu late answers)",
        (unsigned long long)(m->t_done_us - m->t_start_us), (unsigned long)m->sdo_transfers,
        (unsigned long)m->tx_frames, (unsigned long)m->rx_frames, (unsigned long)m->sdo_timeouts,
        (unsigned long)m->sdo_stale);
}

/* drain every pending frame; in lockstep tick on each new SYNC. Returns -1 on a bus error. */
static int drain(host_t *h, ctrl_t *c, int lockstep, long max_ticks, run_stats_t *rs, int64_t *last_sync)
{
    proto_frame_t f;
    uint8_t counter = 0u;
    int r, ev;
    while ((r = host_bus_recv(&h->bus, &f)) != 0) {
        if (r < 0) {
            say("error", "bus receive failed: %s", strerror(errno));
            return -1;
        }
        {
            proto_frame_t g;
            if (co_pdo_from_wire(h->co, &f, c->counter, &g))
                f = g; /* a standard-profile drive's state, as the application reads it */
        }
        if (co_on_frame(h->co, &f))
            continue; /* SDO answers, boot-ups during the boot: the master's */
        ev = ctrl_on_frame(c, &f, &counter);
        if (!lockstep)
            continue;
        if ((ev == CTRL_RX_SYNC || ev == CTRL_RX_SYNC_DUP) && !co_boot_done(h->co)) {
            say("warn", "SYNC %u before the CANopen boot is done: ignored", (unsigned)counter);
            continue;
        }
        if (ev == CTRL_RX_SYNC) {
            h->tick_no = (uint64_t)rs->ticks + 1u;
            before_tick(h, c);
            if (ctrl_tick(c, counter) < 0)
                say("error", "tick %ld failed", rs->ticks + 1);
            rs->ticks++;
            after_tick(h, c);
            *last_sync = now_ns();
            if (max_ticks > 0 && rs->ticks >= max_ticks)
                return 1;
        } else if (ev == CTRL_RX_SYNC_DUP) {
            ctrl_retransmit(c); /* the peer did not get our answer: same answer, no new tick */
            *last_sync = now_ns();
        }
    }
    return 0;
}

static int wait_fd(int fd, int64_t until_ns)
{
    struct pollfd p;
    struct timespec ts;
    int64_t left = until_ns - now_ns();
    if (left < 0)
        left = 0;
    ts = ts_of(left);
    p.fd = fd;
    p.events = POLLIN;
    p.revents = 0;
    return ppoll(&p, 1, &ts, NULL);
}

static int run_lockstep(host_t *h, ctrl_t *c, const opts_t *o, run_stats_t *rs)
{
    const int64_t t0 = now_ns();
    int64_t last_sync = 0, next_hb = t0 + PREOP_HB_NS;
    int r, reported = 0;
    while (!g_stop) {
        int64_t until = c->started ? last_sync + o->peer_timeout_ms * 1000000LL
                                   : (next_hb < t0 + o->connect_timeout_ms * 1000000LL
                                          ? next_hb : t0 + o->connect_timeout_ms * 1000000LL);
        uint64_t co_at = co_next_deadline_us(h->co);
        if (co_at != UINT64_MAX && (int64_t)co_at * 1000LL < until)
            until = (int64_t)co_at * 1000LL;
        if (wait_fd(h->bus.fd, until) < 0 && errno != EINTR) {
            say("error", "poll failed: %s", strerror(errno));
            return EXIT_BUS;
        }
        r = drain(h, c, 1, o->ticks, rs, &last_sync);
        if (r < 0)
            return EXIT_BUS;
        if (r > 0)
            return 0;
        if (g_stop)
            break;
        co_poll(h->co);
        if (co_failed(h, o->channel))
            return EXIT_PEER;
        if (!reported && co_boot_done(h->co)) {
            reported = 1;
            boot_report(h);
        }
        if (!c->started) {
            int64_t now = now_ns();
            if (now - t0 >= o->connect_timeout_ms * 1000000LL) {
                say("error", "no SYNC from the simulator side within %ld ms on %s (lockstep): is it running on the same bus?",
                    o->connect_timeout_ms, o->channel);
                return EXIT_PEER;
            }
            if (now >= next_hb) {
                ctrl_heartbeat_preop(c);
                next_hb = now + PREOP_HB_NS;
            }
        } else if (now_ns() - last_sync >= o->peer_timeout_ms * 1000000LL) {
            say("error", "peer lost: no SYNC for %ld ms after tick %ld (SYNC counter %u) on %s (lockstep)",
                o->peer_timeout_ms, rs->ticks, (unsigned)c->counter, o->channel);
            return EXIT_PEER;
        }
    }
    return 0;
}

static int run_realtime(host_t *h, ctrl_t *c, const opts_t *o, run_stats_t *rs)
{
    const int64_t tick = (int64_t)o->cfg.tick_us * 1000LL;
    int64_t deadline, last_sync = 0;
    struct timespec ts;
    while (!g_stop && !co_boot_done(h->co)) { /* the CANopen boot: bounded by its timeouts */
        uint64_t co_at = co_next_deadline_us(h->co);
        int64_t until = co_at == UINT64_MAX ? now_ns() + 100000000LL : (int64_t)co_at * 1000LL;
        if (wait_fd(h->bus.fd, until) < 0 && errno != EINTR) {
            say("error", "poll failed: %s", strerror(errno));
            return EXIT_BUS;
        }
        if (drain(h, c, 0, 0, rs, &last_sync) < 0)
            return EXIT_BUS;
        co_poll(h->co);
        if (co_failed(h, o->channel))
            return EXIT_PEER;
    }
    if (g_stop)
        return 0;
    boot_report(h);
    deadline = now_ns() + tick;
    while (!g_stop) {
        /* take frames until the deadline, then sleep to it exactly (absolute, no drift) */
        while (!g_stop && now_ns() < deadline) {
            if (wait_fd(h->bus.fd, deadline) < 0 && errno != EINTR) {
                say("error", "poll failed: %s", strerror(errno));
                return EXIT_BUS;
            }
            if (drain(h, c, 0, 0, rs, &last_sync) < 0)
                return EXIT_BUS;
        }
        if (g_stop)
            break;
        ts = ts_of(deadline);
        while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR && !g_stop) {
        }
        h->tick_no = (uint64_t)rs->ticks + 1u;
        co_poll(h->co);
        if (co_failed(h, o->channel))
            return EXIT_PEER;
        before_tick(h, c);
        if (ctrl_tick(c, ctrl_next_counter(c)) < 0)
            say("error", "tick %ld failed", rs->ticks + 1);
        rs->ticks++;
        after_tick(h, c);
        {
            int64_t late = now_ns() - deadline;
            if (late > rs->max_late_ns)
                rs->max_late_ns = late;
            if (late > tick) { /* missed whole periods: count them and re-anchor */
                rs->overruns += (uint64_t)(late / tick);
                deadline += (late / tick) * tick;
            }
        }
        deadline += tick;
        if (o->ticks > 0 && rs->ticks >= o->ticks)
            break;
    }
    return 0;
}

int main(int argc, char **argv)
{
    static ctrl_t ctrl; /* static storage, as on the target: no heap */
    static co_master_t co;
    static host_t host;
    co_node_table_t nodes;
    opts_t o;
    port_t port;
    run_stats_t rs;
    struct sigaction sa;
    char err[256];
    int rc, status;

    if (parse_opts(argc, argv, &o) < 0)
        return EXIT_USAGE;
    host.nv_dir = o.nv_dir;
    host.verbose = o.verbose;
    memset(&port, 0, sizeof port);
    port.user = &host;
    port.now_us = port_now_us;
    port.can_tx = port_can_tx;
    port.log = port_log;
    port.nv_write = port_nv_write;
    port.nv_read = port_nv_read;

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
        say("error", "CANopen master configuration refused: check --sdo-timeout-ms/--bootup-timeout-ms");
        return EXIT_USAGE;
    }
    host.co = &co;
    rc = ctrl_init(&ctrl, &o.cfg, &port);
    if (rc != CTRL_OK) {
        say("error", "controller configuration refused (code %d): check --joints/--tick-ms/--layout", rc);
        return EXIT_USAGE;
    }
    host.ctrl = &ctrl;
    if (o.learn && ctrl_command(&ctrl, PROTO_CMD_LEARN, 0u) != CTRL_OK)
        return EXIT_USAGE;
    if (o.load_slot >= 0) {
        /* checked here first, so a refusal is the one line that says why (and nothing else) */
        if (load_file(&host, (unsigned)o.load_slot, (uint8_t *)&ctrl.params, (uint32_t)sizeof ctrl.params,
                      "option --load") != PORT_OK)
            return EXIT_USAGE;
        if (ctrl_command(&ctrl, PROTO_CMD_LOAD, (uint8_t)o.load_slot) != CTRL_OK ||
            ctrl_command(&ctrl, PROTO_CMD_FREE_RUN, 0u) != CTRL_OK) {
            say("error", "option --load: cannot load learned parameters from slot %d of %s", o.load_slot, o.nv_dir);
            return EXIT_USAGE;
        }
    }
    rc = o.bus_kind == HOST_BUS_UDP ? host_bus_open_udp(&host.bus, o.channel, o.udp_port, err, sizeof err)
                                    : host_bus_open_socketcan(&host.bus, o.channel, err, sizeof err);
    if (rc < 0) {
        say("error", "%s", err);
        return EXIT_BUS;
    }

    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal; /* no SA_RESTART: ppoll/clock_nanosleep return EINTR */
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
    signal(SIGPIPE, SIG_IGN);

    say("info", "%s on %s %s%s, tick %u ms, %u CPG joints, watchdog %u ticks",
        o.lockstep ? "lockstep" : "real time", o.bus_kind == HOST_BUS_UDP ? "udp" : "socketcan",
        o.channel, o.bus_kind == HOST_BUS_UDP ? " (loopback, TTL 0)" : "",
        (unsigned)(o.cfg.tick_us / 1000u), (unsigned)o.cfg.n_joints, (unsigned)o.cfg.watchdog_ticks);
    ctrl_boot(&ctrl);
    (void)co_start(&co); /* NMT reset communication (or, --canopen-boot none, NMT start) */
    memset(&rs, 0, sizeof rs);
    status = o.lockstep ? run_lockstep(&host, &ctrl, &o, &rs) : run_realtime(&host, &ctrl, &o, &rs);
    if (g_stop)
        say("info", "stopped by %s", g_stop == SIGINT ? "SIGINT" : "SIGTERM");
    say("info",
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
