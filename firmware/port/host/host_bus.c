/* host_bus.c - SocketCAN and UDP-multicast transports of the host program (see host_bus.h). */
#define _GNU_SOURCE
#include "host_bus.h"

#include <arpa/inet.h>
#include <errno.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <netinet/in.h>
#include <stdio.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "udp_wire.h"

static int fail(char *err, size_t errlen, int fd, const char *what, const char *arg)
{
    snprintf(err, errlen, "%s %s: %s", what, arg, strerror(errno));
    if (fd >= 0)
        close(fd);
    return -1;
}

int host_bus_open_socketcan(host_bus_t *b, const char *ifname, char *err, size_t errlen)
{
    struct sockaddr_can addr;
    struct ifreq ifr;
    int fd;
    memset(b, 0, sizeof *b);
    b->fd = b->tx_fd = -1;
    if (strlen(ifname) >= IFNAMSIZ) {
        snprintf(err, errlen, "CAN interface name too long: %s", ifname);
        return -1;
    }
    fd = socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK | SOCK_CLOEXEC, CAN_RAW);
    if (fd < 0 && errno == EAFNOSUPPORT) {
        snprintf(err, errlen, "SocketCAN socket for %s: this kernel has no CAN support (no PF_CAN; "
                 "modprobe can-raw vcan, or use --bus udp)", ifname);
        return -1;
    }
    if (fd < 0)
        return fail(err, errlen, -1, "SocketCAN socket for", ifname);
    memset(&ifr, 0, sizeof ifr);
    memcpy(ifr.ifr_name, ifname, strlen(ifname));
    if (ioctl(fd, SIOCGIFINDEX, &ifr) < 0)
        return fail(err, errlen, fd, "no CAN interface", ifname);
    memset(&addr, 0, sizeof addr);
    addr.can_family = AF_CAN;
    addr.can_ifindex = ifr.ifr_ifindex;
    if (bind(fd, (struct sockaddr *)&addr, sizeof addr) < 0)
        return fail(err, errlen, fd, "cannot bind CAN interface", ifname);
    b->kind = HOST_BUS_SOCKETCAN;
    b->fd = b->tx_fd = fd;
    return 0;
}

static int set_int(int fd, int level, int opt, int v)
{
    return setsockopt(fd, level, opt, &v, sizeof v);
}

static int set_u8(int fd, int level, int opt, unsigned char v)
{
    return setsockopt(fd, level, opt, &v, sizeof v);
}

int host_bus_open_udp(host_bus_t *b, const char *group, unsigned port, char *err, size_t errlen)
{
    struct in_addr grp, lo;
    struct sockaddr_in sa;
    struct ip_mreq mreq;
    socklen_t sl = sizeof sa;
    int rx = -1, txs = -1;

    memset(b, 0, sizeof *b);
    b->fd = b->tx_fd = -1;
    if (inet_pton(AF_INET, group, &grp) != 1) {
        snprintf(err, errlen, "UDP group %s is not an IPv4 address (IPv6 multicast needs a "
                 "multicast-capable loopback, which Linux's lo is not; use e.g. %s)", group,
                 HOST_BUS_UDP_GROUP);
        return -1;
    }
    if (!IN_MULTICAST(ntohl(grp.s_addr))) {
        snprintf(err, errlen, "UDP group %s is not a multicast address (224.0.0.0/4)", group);
        return -1;
    }
    if (port < 1u || port > 65535u) {
        snprintf(err, errlen, "UDP port %u out of range 1..65535", port);
        return -1;
    }
    lo.s_addr = htonl(INADDR_LOOPBACK);

    /* receive socket: bound to the group (only datagrams to it), member on lo only, and
     * IP_MULTICAST_ALL off so no other group's traffic on any interface reaches it */
    rx = socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
    if (rx < 0)
        return fail(err, errlen, -1, "UDP socket for", group);
    if (set_int(rx, SOL_SOCKET, SO_REUSEADDR, 1) < 0 || set_int(rx, SOL_SOCKET, SO_REUSEPORT, 1) < 0)
        return fail(err, errlen, rx, "SO_REUSEADDR/SO_REUSEPORT on", group);
    memset(&sa, 0, sizeof sa);
    sa.sin_family = AF_INET;
    sa.sin_addr = grp;
    sa.sin_port = htons((uint16_t)port);
    if (bind(rx, (struct sockaddr *)&sa, sizeof sa) < 0)
        return fail(err, errlen, rx, "cannot bind UDP group", group);
    mreq.imr_multiaddr = grp;
    mreq.imr_interface = lo;
    if (setsockopt(rx, IPPROTO_IP, IP_ADD_MEMBERSHIP, &mreq, sizeof mreq) < 0)
        return fail(err, errlen, rx, "cannot join multicast group on lo:", group);
    /* room for bursts (the kernel caps it at net.core.rmem_max); failure is harmless */
    (void)set_int(rx, SOL_SOCKET, SO_RCVBUF, 1 << 20);
    if (set_int(rx, IPPROTO_IP, IP_MULTICAST_ALL, 0) < 0)
        return fail(err, errlen, rx, "IP_MULTICAST_ALL on", group);
    /* never sends, but the TTL is 0 here too: nothing from this process can leave the host */
    if (set_u8(rx, IPPROTO_IP, IP_MULTICAST_TTL, 0u) < 0)
        return fail(err, errlen, rx, "IP_MULTICAST_TTL 0 on", group);

    /* send socket: 127.0.0.1, ephemeral port, out through lo, TTL 0, looped back to local members */
    txs = socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    if (txs < 0) {
        close(rx);
        return fail(err, errlen, -1, "UDP send socket for", group);
    }
    memset(&sa, 0, sizeof sa);
    sa.sin_family = AF_INET;
    sa.sin_addr = lo;
    sa.sin_port = 0;
    if (bind(txs, (struct sockaddr *)&sa, sizeof sa) < 0 ||
        getsockname(txs, (struct sockaddr *)&sa, &sl) < 0) {
        close(rx);
        return fail(err, errlen, txs, "cannot bind 127.0.0.1 for", group);
    }
    if (setsockopt(txs, IPPROTO_IP, IP_MULTICAST_IF, &lo, sizeof lo) < 0 ||
        set_u8(txs, IPPROTO_IP, IP_MULTICAST_TTL, 0u) < 0 || /* hop limit 0: host-local only */
        set_u8(txs, IPPROTO_IP, IP_MULTICAST_LOOP, 1u) < 0) {
        close(rx);
        return fail(err, errlen, txs, "multicast options (lo, TTL 0, loop) on", group);
    }
    b->kind = HOST_BUS_UDP;
    b->fd = rx;
    b->tx_fd = txs;
    b->own_port = sa.sin_port;
    b->group = grp.s_addr;
    b->port = htons((uint16_t)port);
    return 0;
}

static uint64_t now_bits(void)
{
    struct timespec ts;
    double t;
    uint64_t bits;
    clock_gettime(CLOCK_REALTIME, &ts);
    t = (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9; /* host wire format only, not the controller */
    memcpy(&bits, &t, sizeof bits);
    return bits;
}

int host_bus_send(host_bus_t *b, const proto_frame_t *f)
{
    if (b->kind == HOST_BUS_SOCKETCAN) {
        struct can_frame cf;
        const struct timespec pause = {0, 100000L};
        int tries;
        memset(&cf, 0, sizeof cf);
        cf.can_id = f->id & ((f->flags & PROTO_FRAME_EXT) ? CAN_EFF_MASK : CAN_SFF_MASK);
        if (f->flags & PROTO_FRAME_EXT)
            cf.can_id |= CAN_EFF_FLAG;
        cf.len = f->len > 8u ? 8u : f->len;
        memcpy(cf.data, f->data, cf.len);
        /* A real adapter's queue (txqueuelen, 10 by default) overflows on a tick's burst of ~26
         * frames: ENOBUFS. Retry for at most ~2 ms, then report the frame as not sent (counted);
         * `ip link set can0 txqueuelen 1000` avoids it. vcan never queues. */
        for (tries = 0; tries < 20; tries++) {
            if (write(b->fd, &cf, sizeof cf) == (ssize_t)sizeof cf)
                return 0;
            if (errno != ENOBUFS && errno != EAGAIN && errno != EINTR)
                return -1;
            nanosleep(&pause, NULL);
        }
        return -1;
    } else {
        uint8_t buf[UDPW_ENCODED_MAX];
        struct sockaddr_in dst;
        int n = udpw_encode(f, now_bits(), buf, sizeof buf);
        if (n < 0) {
            errno = EMSGSIZE;
            return -1;
        }
        memset(&dst, 0, sizeof dst);
        dst.sin_family = AF_INET;
        dst.sin_addr.s_addr = b->group;
        dst.sin_port = b->port;
        return sendto(b->tx_fd, buf, (size_t)n, 0, (struct sockaddr *)&dst, sizeof dst) == n ? 0 : -1;
    }
}

static void error_frame(proto_frame_t *f)
{
    memset(f, 0, sizeof *f);
    f->flags = PROTO_FRAME_ERR;
}

int host_bus_recv(host_bus_t *b, proto_frame_t *f)
{
    if (b->kind == HOST_BUS_SOCKETCAN) {
        struct can_frame cf;
        ssize_t n = read(b->fd, &cf, sizeof cf);
        if (n < 0)
            return (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) ? 0 : -1;
        if (n != (ssize_t)sizeof cf) { /* CAN FD (72 bytes) is not enabled; anything else is odd */
            b->wire_errors++;
            error_frame(f);
            return 2;
        }
        memset(f, 0, sizeof *f);
        f->flags = (uint8_t)(((cf.can_id & CAN_EFF_FLAG) ? PROTO_FRAME_EXT : 0u) |
                             ((cf.can_id & CAN_RTR_FLAG) ? PROTO_FRAME_RTR : 0u) |
                             ((cf.can_id & CAN_ERR_FLAG) ? PROTO_FRAME_ERR : 0u));
        f->id = cf.can_id & ((cf.can_id & CAN_EFF_FLAG) ? CAN_EFF_MASK : CAN_SFF_MASK);
        f->len = cf.len > 8u ? 8u : cf.len;
        memcpy(f->data, cf.data, f->len);
        return 1;
    } else {
        uint8_t buf[UDPW_MAX_DATAGRAM + 1];
        struct sockaddr_in src;
        socklen_t sl;
        ssize_t n;
        for (;;) {
            sl = sizeof src;
            n = recvfrom(b->fd, buf, sizeof buf, 0, (struct sockaddr *)&src, &sl);
            if (n < 0)
                return (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) ? 0 : -1;
            if (src.sin_port != b->own_port || src.sin_addr.s_addr != htonl(INADDR_LOOPBACK))
                break;
            b->own_dropped++; /* our own datagram, looped back by IP_MULTICAST_LOOP */
        }
        if (n > UDPW_MAX_DATAGRAM || udpw_decode(buf, (size_t)n, f) != UDPW_OK) {
            b->wire_errors++;
            error_frame(f);
            return 2;
        }
        return 1;
    }
}

void host_bus_close(host_bus_t *b)
{
    if (b->tx_fd >= 0 && b->tx_fd != b->fd)
        close(b->tx_fd);
    if (b->fd >= 0)
        close(b->fd);
    b->fd = b->tx_fd = -1;
}
