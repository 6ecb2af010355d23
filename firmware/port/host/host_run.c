/* host_run.c - the lockstep and the real-time loop of cpgwalk-fw (see host_run.h). */
#define _GNU_SOURCE
#include "host_run.h"

#include <errno.h>
#include <poll.h>
#include <stdint.h>
#include <string.h>
#include <time.h>

#define PREOP_HB_NS 100000000LL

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

/* the master's one-line error, if its boot or a recovery failed; returns HOST_EXIT_PEER then */
static int co_failed(host_t *h, const char *channel)
{
    char line[200];
    if (co_result(h->co) == CO_OK)
        return 0;
    co_status(h->co, line, sizeof line);
    host_say("error", "canopen boot on %s: %s", channel, line);
    return HOST_EXIT_PEER;
}

static void boot_report(host_t *h)
{
    const co_master_t *m = h->co;
    host_say("info", "canopen: boot done in %llu us (%lu SDO transfers, %lu frames sent, %lu received, %lu SDO timeouts, %lu late answers)",
        (unsigned long long)(m->t_done_us - m->t_start_us), (unsigned long)m->sdo_transfers,
        (unsigned long)m->tx_frames, (unsigned long)m->rx_frames, (unsigned long)m->sdo_timeouts,
        (unsigned long)m->sdo_stale);
}

/* drain every pending frame; in lockstep tick on each new SYNC. Returns -1 on a bus error. */
static int drain(host_t *h, ctrl_t *c, int lockstep, long max_ticks, host_run_stats_t *rs, int64_t *last_sync)
{
    proto_frame_t f;
    uint8_t counter = 0u;
    int r, ev;
    while ((r = host_bus_recv(&h->bus, &f)) != 0) {
        if (r < 0) {
            host_say("error", "bus receive failed: %s", strerror(errno));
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
            host_say("warn", "SYNC %u before the CANopen boot is done: ignored", (unsigned)counter);
            continue;
        }
        if (ev == CTRL_RX_SYNC) {
            h->tick_no = (uint64_t)rs->ticks + 1u;
            before_tick(h, c);
            if (ctrl_tick(c, counter) < 0)
                host_say("error", "tick %ld failed", rs->ticks + 1);
            rs->ticks++;
            after_tick(h, c);
            *last_sync = host_now_ns();
            if (max_ticks > 0 && rs->ticks >= max_ticks)
                return 1;
        } else if (ev == CTRL_RX_SYNC_DUP) {
            ctrl_retransmit(c); /* the peer did not get our answer: same answer, no new tick */
            *last_sync = host_now_ns();
        }
    }
    return 0;
}

static int wait_fd(int fd, int64_t until_ns)
{
    struct pollfd p;
    struct timespec ts;
    int64_t left = until_ns - host_now_ns();
    if (left < 0)
        left = 0;
    ts = host_ts_of(left);
    p.fd = fd;
    p.events = POLLIN;
    p.revents = 0;
    return ppoll(&p, 1, &ts, NULL);
}

int host_run_lockstep(host_t *h, ctrl_t *c, const host_opts_t *o, host_run_stats_t *rs)
{
    const int64_t t0 = host_now_ns();
    int64_t last_sync = 0, next_hb = t0 + PREOP_HB_NS;
    int r, reported = 0;
    while (!*h->stop) {
        int64_t until = c->started ? last_sync + o->peer_timeout_ms * 1000000LL
                                   : (next_hb < t0 + o->connect_timeout_ms * 1000000LL
                                          ? next_hb : t0 + o->connect_timeout_ms * 1000000LL);
        uint64_t co_at = co_next_deadline_us(h->co);
        if (co_at != UINT64_MAX && (int64_t)co_at * 1000LL < until)
            until = (int64_t)co_at * 1000LL;
        if (wait_fd(h->bus.fd, until) < 0 && errno != EINTR) {
            host_say("error", "poll failed: %s", strerror(errno));
            return HOST_EXIT_BUS;
        }
        r = drain(h, c, 1, o->ticks, rs, &last_sync);
        if (r < 0)
            return HOST_EXIT_BUS;
        if (r > 0)
            return 0;
        if (*h->stop)
            break;
        co_poll(h->co);
        if (co_failed(h, o->channel))
            return HOST_EXIT_PEER;
        if (!reported && co_boot_done(h->co)) {
            reported = 1;
            boot_report(h);
        }
        if (!c->started) {
            int64_t now = host_now_ns();
            if (now - t0 >= o->connect_timeout_ms * 1000000LL) {
                host_say("error", "no SYNC from the simulator side within %ld ms on %s (lockstep): is it running on the same bus?",
                    o->connect_timeout_ms, o->channel);
                return HOST_EXIT_PEER;
            }
            if (now >= next_hb) {
                ctrl_heartbeat_preop(c);
                next_hb = now + PREOP_HB_NS;
            }
        } else if (host_now_ns() - last_sync >= o->peer_timeout_ms * 1000000LL) {
            host_say("error", "peer lost: no SYNC for %ld ms after tick %ld (SYNC counter %u) on %s (lockstep)",
                o->peer_timeout_ms, rs->ticks, (unsigned)c->counter, o->channel);
            return HOST_EXIT_PEER;
        }
    }
    return 0;
}

int host_run_realtime(host_t *h, ctrl_t *c, const host_opts_t *o, host_run_stats_t *rs)
{
    const int64_t tick = (int64_t)o->cfg.tick_us * 1000LL;
    int64_t deadline, last_sync = 0;
    struct timespec ts;
    while (!*h->stop && !co_boot_done(h->co)) { /* the CANopen boot: bounded by its timeouts */
        uint64_t co_at = co_next_deadline_us(h->co);
        int64_t until = co_at == UINT64_MAX ? host_now_ns() + 100000000LL : (int64_t)co_at * 1000LL;
        if (wait_fd(h->bus.fd, until) < 0 && errno != EINTR) {
            host_say("error", "poll failed: %s", strerror(errno));
            return HOST_EXIT_BUS;
        }
        if (drain(h, c, 0, 0, rs, &last_sync) < 0)
            return HOST_EXIT_BUS;
        co_poll(h->co);
        if (co_failed(h, o->channel))
            return HOST_EXIT_PEER;
    }
    if (*h->stop)
        return 0;
    boot_report(h);
    deadline = host_now_ns() + tick;
    while (!*h->stop) {
        /* take frames until the deadline, then sleep to it exactly (absolute, no drift) */
        while (!*h->stop && host_now_ns() < deadline) {
            if (wait_fd(h->bus.fd, deadline) < 0 && errno != EINTR) {
                host_say("error", "poll failed: %s", strerror(errno));
                return HOST_EXIT_BUS;
            }
            if (drain(h, c, 0, 0, rs, &last_sync) < 0)
                return HOST_EXIT_BUS;
        }
        if (*h->stop)
            break;
        ts = host_ts_of(deadline);
        while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR && !*h->stop) {
        }
        h->tick_no = (uint64_t)rs->ticks + 1u;
        co_poll(h->co);
        if (co_failed(h, o->channel))
            return HOST_EXIT_PEER;
        before_tick(h, c);
        if (ctrl_tick(c, ctrl_next_counter(c)) < 0)
            host_say("error", "tick %ld failed", rs->ticks + 1);
        rs->ticks++;
        after_tick(h, c);
        {
            int64_t late = host_now_ns() - deadline;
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
