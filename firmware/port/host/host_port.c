/* host_port.c - port.h on Linux for cpgwalk-fw (see host_port.h): the monotonic clock, CAN
 * transmit (through the CANopen master's PDO mapping), log lines on stderr. */
#define _GNU_SOURCE
#include "host_port.h"

#include <errno.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "host_store.h"

int64_t host_now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

struct timespec host_ts_of(int64_t ns)
{
    struct timespec ts;
    ts.tv_sec = (time_t)(ns / 1000000000LL);
    ts.tv_nsec = (long)(ns % 1000000000LL);
    return ts;
}

void host_say(const char *level, const char *fmt, ...)
{
    va_list ap;
    char line[512];
    va_start(ap, fmt);
    vsnprintf(line, sizeof line, fmt, ap);
    va_end(ap);
    fprintf(stderr, HOST_PROG ": %s: %s\n", level, line);
}

/* ---- port.h for the host ---- */
static uint64_t port_now_us(void *user)
{
    (void)user;
    return (uint64_t)(host_now_ns() / 1000);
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
        host_say("warn", "transmit of id 0x%03X failed: %s", (unsigned)f->id, strerror(errno));
    return PORT_E_IO;
}

static void port_log(void *user, int level, const char *event, int32_t a, int32_t b)
{
    host_t *h = (host_t *)user;
    static const char *const names[] = {"debug", "info", "warn", "error"};
    if (level < PORT_LOG_INFO && !h->verbose)
        return;
    host_say(names[level & 3], "tick %llu: %s: a=%ld b=%ld", (unsigned long long)h->tick_no, event,
        (long)a, (long)b);
}

void host_port_init(port_t *port, host_t *h)
{
    memset(port, 0, sizeof *port);
    port->user = h;
    port->now_us = port_now_us;
    port->can_tx = port_can_tx;
    port->log = port_log;
    port->nv_write = host_store_write;
    port->nv_read = host_store_read;
}
