"""sim.bus.udp_loopback: python-can's udp_multicast wire format, pinned to the loopback interface."""
from __future__ import annotations

import os
import socket
import struct

import can
import pytest
from can.interfaces.udp_multicast.utils import unpack_message

from sim.bus.udp_loopback import LoopbackUdpBus

GROUP = "239.74.163.2"


@pytest.fixture
def port() -> int:
    return 58000 + os.getpid() % 1000


def test_sockets_are_host_local(port: int) -> None:
    bus = LoopbackUdpBus(GROUP, port)
    try:
        for s in (bus._rx, bus._tx):
            assert struct.unpack("@I", s.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 4))[0] == 0
        assert bus._tx.getsockname()[0] == "127.0.0.1"
        assert bus._rx.getsockname() == (GROUP, port)
        assert socket.inet_ntoa(bus._tx.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, 4)) == "127.0.0.1"
    finally:
        bus.shutdown()


def test_frames_cross_between_buses_but_not_back_to_the_sender(port: int) -> None:
    a, b = LoopbackUdpBus(GROUP, port), LoopbackUdpBus(GROUP, port)
    try:
        a.send(can.Message(arbitration_id=0x18D, data=bytes(range(8)), is_extended_id=False))
        m = b.recv(2.0)
        assert m is not None and m.arbitration_id == 0x18D and bytes(m.data) == bytes(range(8))
        assert a.recv(0.1) is None and a.own_dropped == 1
        a.send_raw(b"\x93\x01\x02")                   # not a frame map: counted, not raised
        a.send(can.Message(arbitration_id=0x080, data=b"\x05", is_extended_id=False))
        m = b.recv(2.0)
        assert m is not None and m.arbitration_id == 0x080 and b.wire_errors == 1
    finally:
        a.shutdown()
        b.shutdown()


def test_a_plain_socket_sees_python_cans_wire_format(port: int) -> None:
    """Datagrams are python-can 4.6.1's msgpack maps (so python-can tools and the firmware read them)."""
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
    rx.bind((GROUP, port))
    rx.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, socket.inet_aton(GROUP) + socket.inet_aton("127.0.0.1"))
    rx.settimeout(2.0)
    bus = LoopbackUdpBus(GROUP, port)
    try:
        bus.send(can.Message(arbitration_id=0x201, data=b"\x01\x02\x01\x07", is_extended_id=False, timestamp=1.25))
        data, src = rx.recvfrom(4096)
        assert src[0] == "127.0.0.1"
        m = unpack_message(data, check=True)
        assert (m.arbitration_id, bytes(m.data), m.dlc, m.timestamp, m.is_extended_id) == (0x201, b"\x01\x02\x01\x07", 4, 1.25, False)
    finally:
        bus.shutdown()
        rx.close()


@pytest.mark.parametrize("group", ["ff15::1", "127.0.0.1", "not-an-address"])
def test_refuses_groups_that_are_not_ipv4_multicast(group: str) -> None:
    with pytest.raises(can.CanInitializationError):
        LoopbackUdpBus(group, 43113)
