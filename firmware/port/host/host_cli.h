/*
 * host_cli.h - cpgwalk-fw's command line: the options (see --help, or usage() in host_cli.c) into
 * the controller's, the CANopen master's and the program's own configuration.
 *
 * Every refusal is one line on stderr naming the option and what it accepts.
 */
#ifndef HOST_CLI_H
#define HOST_CLI_H

#include <stdint.h>
#include <stdio.h>

#include "co_master.h"
#include "ctrl_app.h"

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
} host_opts_t;

#define HOST_CLI_OK 0
#define HOST_CLI_HELP 1    /* -h/--help: print host_cli_usage(stdout) and exit 0 */
#define HOST_CLI_ERROR (-1) /* refused (the line is printed): exit status 2 */

/* argv into o (all defaults first). Returns HOST_CLI_OK, HOST_CLI_HELP or HOST_CLI_ERROR. */
int host_cli_parse(int argc, char **argv, host_opts_t *o);
void host_cli_usage(FILE *to);

/* A non-negative decimal number to fixed point with `frac` fraction bits, rounded to nearest (ties
 * up): digits with at most one '.', at least one digit, then optionally e|E, a sign and digits
 * ("0.5", ".5", "2", "5.", "1e-05": what Python's %g writes); no sign, space, inf, nan or hex.
 * Digits after the tenth significant one are ignored (they are far below the LSB of Q7.24 and
 * Q4.27 except within 1e-10 of a rounding tie). Returns 0 and *out, or -1 when s is not such a
 * number, is 128 characters or longer (no option passes one), or rounds above max_fixed (> 0).
 * Not the controller path: it uses strtod (host_cli.c says why that is exact enough). */
int host_cli_decimal(const char *s, unsigned frac, int32_t max_fixed, int32_t *out);

#endif /* HOST_CLI_H */
