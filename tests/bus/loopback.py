"""python-can buses pinned to this host, the way the cpgwalk firmware's UDP transport is.

python-can 4.6.1's udp_multicast bus (can/interfaces/udp_multicast/bus.py) binds ("", port) and
joins the group on INADDR_ANY, i.e. on the interface of the default route. Where there is none (a
network namespace with only `lo`, a CI sandbox) that join fails with ENODEV inside python-can's
constructor, before anything could move the socket; where there is one (eth0), the datagrams
would be looped back on eth0, where the firmware (member on lo only, IP_MULTICAST_ALL off) does
not listen. So this module keeps python-can's own bus class for everything a test peer relies on
(its send, receive, timestamps and msgpack wire format) and only makes its socket differently, as
sim/bus/udp_loopback.py and the firmware do: bound to the group address, member on 127.0.0.1,
IP_MULTICAST_IF 127.0.0.1, TTL 0 (a datagram with TTL 0 is never forwarded off the host).
Only IPv4 groups: Linux's lo has no MULTICAST flag, so IPv6 multicast cannot be sent on it.
"""
from __future__ import annotations

import socket
import struct
from typing import Any

import can
from can.interfaces.udp_multicast.bus import SO_TIMESTAMPNS, GeneralPurposeUdpMulticastBus, UdpMulticastBus

DEFAULT_GROUP = "239.74.163.2"  # python-can UdpMulticastBus.DEFAULT_GROUP_IPv4
DEFAULT_PORT = 43113
LOOPBACK = "127.0.0.1"
_IP_MULTICAST_ALL = getattr(socket, "IP_MULTICAST_ALL", 49)  # Linux value (in.h)


class _LoopbackMulticast(GeneralPurposeUdpMulticastBus):
    """python-can's multicast socket handler with the socket made on lo (TTL 0) instead."""

    def _create_socket(self, address_family: socket.AddressFamily) -> socket.socket:
        if address_family != socket.AF_INET:
            raise OSError(f"{self.group}: only IPv4 multicast works on the loopback interface")
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            lo = socket.inet_aton(LOOPBACK)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, struct.pack("@I", 0))
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
            self.timestamp_nanosecond = True
            sock.bind((self.group, self.port))   # only datagrams sent to the group
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, socket.inet_aton(self.group) + lo)
            sock.setsockopt(socket.IPPROTO_IP, _IP_MULTICAST_ALL, 0)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, lo)
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            ttl = struct.unpack("@I", sock.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 4))[0]
            if ttl != 0:
                raise OSError(f"multicast TTL reads {ttl}, not 0")
            return sock
        except OSError as exc:
            sock.close()
            raise can.CanInitializationError(f"udp bus {self.group}:{self.port} on lo: {exc}") from exc


class LoopbackUdpMulticastBus(UdpMulticastBus):
    """python-can's UdpMulticastBus (classic CAN frames) whose socket lives on lo with TTL 0."""

    def __init__(self, channel: str = DEFAULT_GROUP, port: int = DEFAULT_PORT, **kwargs: Any) -> None:
        if ":" in channel:
            raise ValueError(f"{channel}: only IPv4 multicast groups work on the loopback interface")
        # UdpMulticastBus.__init__ would make its socket on the default route's interface: set up
        # the same two attributes it sets (python-can 4.6.1, pinned in requirements.txt) ourselves
        can.BusABC.__init__(self, channel, **kwargs)
        self._multicast = _LoopbackMulticast(channel, port, 0)
        self._can_protocol = can.CanProtocol.CAN_20


def udp_bus(group: str = DEFAULT_GROUP, port: int = DEFAULT_PORT) -> can.BusABC:
    """A python-can udp_multicast bus on the loopback interface with hop limit / TTL 0."""
    return LoopbackUdpMulticastBus(group, port)
