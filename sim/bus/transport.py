"""Opens the bus by name: `socketcan` (vcan0, can0), `udp` (host-local), `virtual` (in-process tests)."""
from __future__ import annotations

import os
import socket

import can

from sim.bus.udp_loopback import DEFAULT_GROUP, DEFAULT_PORT, LoopbackUdpBus

KINDS = ("socketcan", "udp", "virtual")


def have_socketcan(iface: str = "vcan0") -> bool:
    """True when this kernel has SocketCAN and `iface` exists and is up."""
    if not hasattr(socket, "AF_CAN"):
        return False
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        s.close()
    except OSError:
        return False
    try:
        with open(f"/sys/class/net/{iface}/operstate") as f:
            state = f.read().strip()
        with open(f"/sys/class/net/{iface}/flags") as f:
            up = int(f.read().strip(), 16) & 1
    except OSError:
        return False
    return bool(up) or state in ("up", "unknown")


def open_bus(kind: str, channel: str | None = None, port: int = DEFAULT_PORT) -> can.BusABC:
    """A python-can bus. socketcan: channel = interface (default vcan0); udp: channel = IPv4
    multicast group (default python-can's 239.74.163.2) on lo with TTL 0; virtual: python-can's
    in-process bus (channel = its name)."""
    if kind == "socketcan":
        iface = channel or "vcan0"
        if not os.path.exists(f"/sys/class/net/{iface}"):
            raise can.CanInitializationError(f"socketcan: no interface {iface} (no CAN in this kernel, or not "
                                             f"created: ip link add dev {iface} type vcan; ip link set up {iface})")
        return can.Bus(interface="socketcan", channel=iface, receive_own_messages=False, fd=False)
    if kind == "udp":
        return LoopbackUdpBus(channel or DEFAULT_GROUP, port)
    if kind == "virtual":
        return can.Bus(interface="virtual", channel=channel or "cpgwalk", receive_own_messages=False)
    raise ValueError(f"unknown bus kind {kind!r} (one of {', '.join(KINDS)})")
