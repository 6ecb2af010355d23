/* host_cli.c - cpgwalk-fw's command line (see host_cli.h). */
#define _GNU_SOURCE
#include "host_cli.h"

#include <errno.h>
#include <getopt.h>
#include <limits.h>
#include <stdlib.h>
#include <string.h>

#include "host_bus.h"
#include "host_port.h"
#include "proto.h"

void host_cli_usage(FILE *to)
{
    fprintf(to,
        "usage: " HOST_PROG " [options]\n"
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
        "  --heading-reflex GAIN,GAIN_I,U_MAX[,GAIN_Y]   turn a foot out on rlj1/llj1 against the\n"
        "                           heading integrated from IMU_GYRO z (teachers/heading.py): gains in\n"
        "                           rad/rad and rad/(rad s), 0..64, largest toe-out U_MAX 0..0.5 rad;\n"
        "                           GAIN_Y (1/s, 0..64, default 0) steers the heading to -GAIN_Y times\n"
        "                           its integral (holds the line); decimal numbers, e.g. 0.5,0.5,0.1\n"
        "                           (default off)\n"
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
        host_say("error", "option %s: '%s' is not an integer in %ld..%ld", opt, s, lo, hi);
        return -1;
    }
    *out = v;
    return 0;
}

/* The host's command line is not the controller path (that one has no floating point), so the C
 * library converts the number: the syntax is checked first (strtod alone would also take a sign,
 * leading space, inf, nan and hex), digits past the tenth significant one become '0', strtod
 * (correctly rounded: glibc; the program never calls setlocale, so '.' is the decimal point) gives
 * the nearest double, and that is scaled by 2^frac (exact) and rounded half up (exact below 2^52;
 * anything above is refused). For an input of at most 10 significant digits this is the decimal's
 * own value rounded to nearest, ties up: such a decimal D 10^-n is never on a tie (2k+1) 2^-(frac+1)
 * (a tie needs 18 and more significant digits), and its distance to one, at least
 * 1 / (5^n 2^(frac+1)), is 6 times half a double's ulp or more at every value up to the limits (64
 * in Q7.24, 0.5 in Q4.27). tests/bus/test_host_cli.py holds it against the outputs of the integer
 * parser this replaced and against an exact model. The one new refusal, 128 characters and more,
 * changes no accepted option: --heading-reflex takes at most 127 for all its numbers. */
int host_cli_decimal(const char *s, unsigned frac, int32_t max_fixed, int32_t *out)
{
    char buf[128], *end;
    size_t i, n = strlen(s);
    unsigned sig = 0u;
    int in_mantissa = 1;
    double v, q;
    int64_t r;
    if (n == 0u || n >= sizeof buf || frac > 30u || max_fixed <= 0)
        return -1;
    if (!((s[0] >= '0' && s[0] <= '9') || s[0] == '.'))
        return -1;
    for (i = 0u; i < n; i++) {
        char ch = s[i];
        if (ch == 'e' || ch == 'E') {
            in_mantissa = 0;
        } else if (ch >= '0' && ch <= '9') {
            if (in_mantissa) {
                if (sig >= 10u)
                    ch = '0';      /* beyond the tenth significant digit */
                else if (sig > 0u || ch != '0')
                    sig++;
            }
        } else if (ch != '.' && ch != '+' && ch != '-') {
            return -1;
        }
        buf[i] = ch;
    }
    buf[n] = '\0';
    errno = 0;
    v = strtod(buf, &end);
    if (end == buf || *end != '\0')
        return -1;             /* not one number, e.g. "1e", "1.2.3", ".", "1e+" */
    if (errno == ERANGE && v > 1.0)
        return -1;             /* overflow (HUGE_VAL) */
    /* errno == ERANGE with v <= 1: underflow, a value far below the LSB: it rounds to 0 */
    if (!(v >= 0.0) || v > 2147483648.0)
        return -1;
    q = v * (double)((uint32_t)1 << frac); /* exact; < 2^61 */
    r = (int64_t)(q + 0.5);                 /* floor(q + 1/2): q >= 0, and exact below 2^52 */
    if (r > (int64_t)max_fixed)
        return -1;
    *out = (int32_t)r;
    return 0;
}

/* --heading-reflex GAIN,GAIN_I,U_MAX[,GAIN_Y] -> cfg->hdg (GAIN_Y, the line-holding term, 0 if absent) */
static int parse_heading(const char *opt, const char *s, hdg_config_t *h)
{
    static const char *const names[4] = {"GAIN", "GAIN_I", "U_MAX", "GAIN_Y"};
    char buf[128], *part[4], *comma;
    int32_t v[4] = {0, 0, 0, 0};
    unsigned k, n;
    if (strlen(s) >= sizeof buf) {
        host_say("error", "option %s: '%s' is too long", opt, s);
        return -1;
    }
    strcpy(buf, s);
    part[0] = buf;
    for (k = 1u; k < 4u; k++) {
        comma = strchr(part[k - 1u], ',');
        if (comma == NULL)
            break;
        *comma = '\0';
        part[k] = comma + 1;
    }
    n = k;
    if (n < 3u || strchr(part[n - 1u], ',') != NULL) {
        host_say("error", "option %s: '%s' is not GAIN,GAIN_I,U_MAX[,GAIN_Y] (three or four decimal numbers, e.g. 0.5,0.5,0.1)", opt, s);
        return -1;
    }
    for (k = 0u; k < n; k++) {
        const int is_u = k == 2u;
        if (host_cli_decimal(part[k], is_u ? 27u : 24u, is_u ? HDG_U_MAX_MAX_Q27 : HDG_GAIN_MAX_Q24, &v[k]) < 0) {
            host_say("error", "option %s: %s '%s' is not a decimal number in %s", opt, names[k], part[k],
                is_u ? "0..0.5 (rad)" : "0..64");
            return -1;
        }
    }
    h->gain_q24 = v[0];
    h->gain_i_q24 = v[1];
    h->gain_y_q24 = v[3];
    h->u_max_q27 = v[2];
    return 0;
}

/* comma-separated joint names -> canonical indices; returns the count or -1 */
static int parse_joints(const char *opt, const char *s, uint8_t *out, unsigned max)
{
    char buf[256], *tok, *save = NULL;
    unsigned n = 0u, k;
    if (strlen(s) >= sizeof buf) {
        host_say("error", "option %s: list too long", opt);
        return -1;
    }
    strcpy(buf, s);
    for (tok = strtok_r(buf, ",", &save); tok != NULL; tok = strtok_r(NULL, ",", &save)) {
        int j = proto_joint_index(tok);
        if (j < 0) {
            host_say("error", "option %s: unknown joint '%s' (SimSpark names hj1 hj2 raj1-4 laj1-4 rlj1-6 llj1-6)", opt, tok);
            return -1;
        }
        for (k = 0u; k < n; k++)
            if (out[k] == (uint8_t)j) {
                host_say("error", "option %s: joint '%s' given twice", opt, tok);
                return -1;
            }
        if (n >= max) {
            host_say("error", "option %s: more than %u joints", opt, max);
            return -1;
        }
        out[n++] = (uint8_t)j;
    }
    if (n == 0u) {
        host_say("error", "option %s: no joint given", opt);
        return -1;
    }
    return (int)n;
}

int host_cli_parse(int argc, char **argv, host_opts_t *o)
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
                host_say("error", "option --bus: '%s' is not socketcan or udp", optarg);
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
                host_say("error", "option --layout: '%s' is not two-layer or per-joint", optarg);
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
                host_say("error", "option --canopen-boot: '%s' is not full, enable or none", optarg);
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
        case 'h': return HOST_CLI_HELP;
        default:
            host_say("error", "unknown option or missing argument: %s (see --help)", argv[optind - 1]);
            return -1;
        }
    }
    if (optind < argc) {
        host_say("error", "unexpected argument '%s' (see --help)", argv[optind]);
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
            host_say("error", "option --rhythm: '%s' is not one of the --joints", rhythm);
            return -1;
        }
        o->cfg.rhythm_joint = (uint8_t)found;
    }
    if ((o->learn || o->load_slot >= 0) && (o->learn && o->load_slot >= 0)) {
        host_say("error", "options --learn and --load exclude each other");
        return -1;
    }
    if (o->load_slot >= 0 && o->nv_dir == NULL) {
        host_say("error", "option --load needs --nv-dir");
        return -1;
    }
    o->cfg.produce_sync = (uint8_t)(o->lockstep ? 0u : 1u);
    if (o->std_mask != 0u && o->lockstep) {
        host_say("error", "option --standard-pdo: real time only (lockstep needs the compact PDOs' SYNC echo)");
        return -1;
    }
    {   /* the heartbeat consumer counts ticks (deterministic in lockstep) */
        long ms = o->hb_consumer_ms > 0 ? o->hb_consumer_ms : (long)o->co.heartbeat_ms * 3L / 2L;
        long ticks = (ms * 1000L + (long)o->cfg.tick_us - 1L) / (long)o->cfg.tick_us;
        o->co.hb_consumer_ticks = (uint16_t)(ticks < 1L ? 1L : ticks > 65535L ? 65535L : ticks);
    }
    return 0;
}
