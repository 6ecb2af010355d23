"""python-can's udp_multicast bus, pinned to this host: the same wire format, loopback only.

python-can 4.6.1's `UdpMulticastBus` (can/interfaces/udp_multicast/bus.py) sets IP_MULTICAST_TTL
from its hop_limit argument (default 1), binds ("", port) on every address and joins the group on
INADDR_ANY, i.e. on the interface of the default route; it cannot tell its own looped-back
datagrams from others' and raises CanOperationError on a datagram that is not a frame map. For a
bus that must never leave the machine, this class keeps python-can's wire format (its own
`pack_message` / `unpack_message`: one msgpack map per frame) and does the sockets the way the
firmware's UDP transport does (firmware/port/host/host_bus.c), so both ends agree exactly:

- receive socket bound to the *group* address (only datagrams sent to the group), member on
  127.0.0.1 only, IP_MULTICAST_ALL off, IP_MULTICAST_TTL 0;
- send socket bound to 127.0.0.1 (ephemeral port), IP_MULTICAST_IF 127.0.0.1, TTL 0 (a datagram
  with TTL 0 is never forwarded off the host), loopback on so local members get it;
- our own datagrams come back through the loopback and are dropped by their source port;
- a datagram that is not a frame map is counted in `wire_errors` and skipped, never raised.

IPv4 groups only: Linux's lo has no MULTICAST flag for IPv6.
"""
from __future__ import annotations

import ipaddress
import select
import socket
import struct
import time
from typing import Any, Optional

import can
from can.interfaces.udp_multicast.utils import pack_message, unpack_message

DEFAULT_GROUP = "239.74.163.2"   # python-can UdpMulticastBus.DEFAULT_GROUP_IPv4 (and the firmware's)
DEFAULT_PORT = 43113             # python-can's default port
LOOPBACK = "127.0.0.1"
_IP_MULTICAST_ALL = getattr(socket, "IP_MULTICAST_ALL", 49)  # Linux value (in.h)


class LoopbackUdpBus(can.BusABC):
    """A python-can bus speaking udp_multicast's wire format on the loopback interface only."""

    def __init__(self, channel: str = DEFAULT_GROUP, port: int = DEFAULT_PORT, **kwargs: Any) -> None:
        try:
            grp = ipaddress.ip_address(channel)
        except ValueError:
            raise can.CanInitializationError(f"udp bus: channel {channel!r} is not an IP address") from None
        if grp.version != 4:
            raise can.CanInitializationError(f"udp bus: {channel} is IPv6; Linux's lo carries IPv4 multicast only")
        if not grp.is_multicast:
            raise can.CanInitializationError(f"udp bus: {channel} is not a multicast group (224.0.0.0/4)")
        if not 1 <= int(port) <= 65535:
            raise can.CanInitializationError(f"udp bus: port {port} out of range 1..65535")
        super().__init__(channel=channel, **kwargs)
        self.group, self.port = str(grp), int(port)
        self.wire_errors = 0
        self.own_dropped = 0
        lo = socket.inet_aton(LOOPBACK)
        ttl0 = struct.pack("@I", 0)
        self._rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
            self._rx.bind((self.group, self.port))
            self._rx.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, socket.inet_aton(self.group) + lo)
            self._rx.setsockopt(socket.IPPROTO_IP, _IP_MULTICAST_ALL, 0)
            self._rx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, ttl0)
            try:
                self._rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            except OSError:
                pass  # capped by net.core.rmem_max; the default also holds many ticks
            self._rx.setblocking(False)
            self._tx.bind((LOOPBACK, 0))
            self._tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, lo)
            self._tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, ttl0)
            self._tx.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            for s in (self._rx, self._tx):
                ttl = struct.unpack("@I", s.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 4))[0]
                if ttl != 0:
                    raise OSError(f"multicast TTL reads {ttl}, not 0")
        except OSError as exc:
            self._rx.close()
            self._tx.close()
            raise can.CanInitializationError(f"udp bus {self.group}:{self.port} on lo: {exc}") from None
        self._own = self._tx.getsockname()
        self._dest = (self.group, self.port)
        self.channel_info = f"udp {self.group}:{self.port} on lo, TTL 0"

    def _recv_internal(self, timeout: Optional[float]) -> tuple[Optional[can.Message], bool]:
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if end is None else max(0.0, end - time.monotonic())
            try:
                ready, _, _ = select.select([self._rx], [], [], left)
            except (OSError, ValueError) as exc:
                raise can.CanOperationError(f"udp bus: wait failed: {exc}") from None
            if not ready:
                return None, False
            try:
                data, src = self._rx.recvfrom(4096)
            except BlockingIOError:
                continue
            except OSError as exc:
                raise can.CanOperationError(f"udp bus: receive failed: {exc}") from None
            if src == self._own:
                self.own_dropped += 1
                continue
            try:
                msg = unpack_message(data, replace={"timestamp": time.time()}, check=True)
            except Exception:  # not a frame map (garbage on the bus): count it, go on
                self.wire_errors += 1
                continue
            if msg.is_fd:
                self.wire_errors += 1
                continue
            msg.is_rx = True
            return msg, False

    def send(self, msg: can.Message, timeout: Optional[float] = None) -> None:
        if msg.is_fd:
            raise can.CanOperationError("udp bus: classic CAN only (no FD frames)")
        data = pack_message(msg)
        try:
            n = self._tx.sendto(data, self._dest)
        except OSError as exc:
            raise can.CanOperationError(f"udp bus: send failed: {exc}") from None
        if n != len(data):
            raise can.CanOperationError("udp bus: short send")

    def send_raw(self, data: bytes) -> None:
        """A raw datagram to the group (tests: garbage on the wire)."""
        self._tx.sendto(data, self._dest)

    def fileno(self) -> int:
        return self._rx.fileno()

    def shutdown(self) -> None:
        super().shutdown()
        for s in (self._rx, self._tx):
            try:
                s.close()
            except OSError:
                pass
