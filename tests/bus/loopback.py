"""python-can buses pinned to this host, the way the cpgwalk firmware's UDP transport is.

python-can 4.6.1's udp_multicast bus (can/interfaces/udp_multicast/bus.py) sets the TTL / hop
limit from its `hop_limit` argument (IP_MULTICAST_TTL / IPV6_MULTICAST_HOPS), binds ("", port)
and joins the group on INADDR_ANY, i.e. on the interface of the default route (eth0 here). Packets
with TTL 0 never leave the host, but they would be looped back on eth0, where the firmware (member
on lo only, IP_MULTICAST_ALL off) does not listen. So after python-can has made its socket, this
module moves it to the loopback interface through its public fileno(): IP_MULTICAST_IF 127.0.0.1,
membership dropped on the default interface and added on 127.0.0.1, TTL set to 0 again.
Only IPv4 groups: Linux's lo has no MULTICAST flag, so IPv6 multicast cannot be sent on it.
(python-can itself still binds port 43113 on all addresses; nothing here can change that.)
"""
from __future__ import annotations

import socket
import struct

import can

DEFAULT_GROUP = "239.74.163.2"  # python-can UdpMulticastBus.DEFAULT_GROUP_IPv4
DEFAULT_PORT = 43113


def pin_to_loopback(bus: can.BusABC, group: str) -> None:
    """Moves a python-can udp_multicast bus's socket onto lo with TTL 0."""
    sock = socket.socket(fileno=bus.fileno())  # the same socket, borrowed
    try:
        grp = socket.inet_aton(group)
        lo = socket.inet_aton("127.0.0.1")
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, struct.pack("@I", 0))
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, lo)
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        try:
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_DROP_MEMBERSHIP, grp + socket.inet_aton("0.0.0.0"))
        except OSError:
            pass  # no default route: python-can's join already went to lo or nowhere
        try:
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, grp + lo)
        except OSError as exc:
            if exc.errno != 98:  # EADDRINUSE: already a member on lo
                raise
        ttl = struct.unpack("@I", sock.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 4))[0]
        if ttl != 0:
            raise RuntimeError(f"multicast TTL is {ttl}, not 0")
    finally:
        sock.detach()  # python-can keeps owning the descriptor


def udp_bus(group: str = DEFAULT_GROUP, port: int = DEFAULT_PORT) -> can.BusABC:
    """A python-can udp_multicast bus on the loopback interface with hop limit / TTL 0."""
    if ":" in group:
        raise ValueError(f"{group}: only IPv4 multicast groups work on the loopback interface")
    bus = can.Bus(interface="udp_multicast", channel=group, port=port, hop_limit=0, fd=False)
    try:
        pin_to_loopback(bus, group)
    except Exception:
        bus.shutdown()
        raise
    return bus
