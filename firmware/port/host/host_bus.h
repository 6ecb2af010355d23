/*
 * host_bus.h - the Linux host's CAN transports: a SocketCAN raw socket, or python-can's
 * udp_multicast wire format on the loopback interface (multicast TTL 0: never leaves the host).
 */
#ifndef HOST_BUS_H
#define HOST_BUS_H

#include <stddef.h>
#include <stdint.h>
#include "proto_frame.h"

#define HOST_BUS_SOCKETCAN 1
#define HOST_BUS_UDP 2

#define HOST_BUS_UDP_GROUP "239.74.163.2" /* python-can UdpMulticastBus.DEFAULT_GROUP_IPv4 */
#define HOST_BUS_UDP_PORT 43113u          /* python-can's default port */

typedef struct {
    int kind;
    int fd;              /* the receive socket (poll it) */
    int tx_fd;           /* UDP: the send socket (its source port tells our own datagrams) */
    uint16_t own_port;   /* UDP: the send socket's port, network order */
    uint32_t group;      /* UDP: group address, network order */
    uint16_t port;       /* UDP: port, network order */
    uint32_t own_dropped;   /* UDP: our own looped-back datagrams skipped */
    uint32_t wire_errors;   /* datagrams that were not a frame map / short CAN reads */
} host_bus_t;

/* Open; on failure return -1 with a one-line reason in err. */
int host_bus_open_socketcan(host_bus_t *b, const char *ifname, char *err, size_t errlen);
int host_bus_open_udp(host_bus_t *b, const char *group, unsigned port, char *err, size_t errlen);
/* 0 sent, -1 failed (errno kept) */
int host_bus_send(host_bus_t *b, const proto_frame_t *f);
/* Non-blocking: 1 a frame in *f, 0 nothing pending, 2 a datagram/read that is not a frame
 * (counted in wire_errors; *f is then an error frame), -1 socket error (errno kept). */
int host_bus_recv(host_bus_t *b, proto_frame_t *f);
void host_bus_close(host_bus_t *b);

#endif /* HOST_BUS_H */
