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

With the C fast path (sim/bus/fastpath.py) the lockstep driver queues a tick's frames with
`queue()` and sends them with `flush_queue()`: one sendmmsg, still one datagram per frame, the
bytes msgpack-python writes; `recv_fast()` takes datagrams by recvmmsg and decodes python-can's
canonical map in C (anything else goes through python-can's unpack_message as before). `send()`
and `recv()` stay python-can's.

IPv4 groups only: Linux's lo has no MULTICAST flag for IPv6.
"""
from __future__ import annotations

import errno
import ipaddress
import os
import select
import socket
import struct
import time
from typing import Any, Optional

import can
from can.interfaces.udp_multicast.utils import pack_message, unpack_message

from sim.bus import fastpath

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
        self._c: Any = None
        ff = fastpath.load()
        if ff is not None:
            self._ffi, self._lib = ff
            u = self._c = self._ffi.new("bf_udp_t *")
            u.rx_fd, u.tx_fd = self._rx.fileno(), self._tx.fileno()
            u.own_addr = struct.unpack("=I", socket.inet_aton(self._own[0]))[0]
            u.own_port = socket.htons(self._own[1])
            u.dst_addr = struct.unpack("=I", socket.inet_aton(self.group))[0]
            u.dst_port = socket.htons(self.port)
            self._cf = self._ffi.new("bf_frame_t *")
            self._craw = self._ffi.new("const uint8_t **")
            self._crawlen = self._ffi.new("int *")

    @property
    def fast(self) -> bool:
        """The C path is there: queue / flush_queue / recv_fast."""
        return self._c is not None

    def queue(self, msg: can.Message) -> None:
        """A frame for the next flush_queue() (fast path only)."""
        data = bytes(msg.data)
        if msg.is_fd or self._lib.bf_tx_add(self._c, msg.arbitration_id, (1 if msg.is_extended_id else 0) | (
                2 if msg.is_remote_frame else 0) | (4 if msg.is_error_frame else 0), msg.dlc, data, len(data)) != 0:
            raise can.CanOperationError(f"udp bus: frame 0x{msg.arbitration_id:X} not queued (FD, more than 8 "
                                        "bytes, or more than 512 frames queued)")

    def queued(self) -> int:
        return int(self._c.tx_n) if self._c is not None else 0

    def flush_queue(self, timestamp: float, log: Any = None) -> int:
        """Sends the queued frames, each stamped `timestamp` (as msg.timestamp was), and logs the
        ones that went out into `log` (a bf_log_t *, or None). Returns how many went; raises
        can.CanOperationError naming the first frame that did not."""
        if self._c.tx_n == 0:
            return 0
        rc = self._lib.bf_tx_flush(self._c, log if log is not None else self._ffi.NULL, timestamp)
        sent = int(self._c.tx_sent)
        if rc != 0:
            err = int(self._c.err)
            raise can.CanOperationError(f"udp bus: send of 0x{self._c.txq[0].id:03X} failed: "
                                        f"{os.strerror(err) if err else 'short send'}")
        return sent

    def _decode(self, data: bytes) -> Optional[can.Message]:
        """A datagram as python-can's frame map, or None (counted as a wire error): garbage on the
        bus, or a CAN FD frame this classic bus does not carry."""
        try:
            msg = unpack_message(data, replace={"timestamp": time.time()}, check=True)
        except Exception:   # not a frame map: count it, go on
            self.wire_errors += 1
            return None
        if msg.is_fd:
            self.wire_errors += 1
            return None
        msg.is_rx = True
        return msg

    def recv_fast(self, timeout: float) -> Optional["RxFrame"]:
        """The next frame from another sender within `timeout` s (0: only what has arrived), or
        None. Raises can.CanOperationError on a receive error, as recv() does."""
        u, lib = self._c, self._lib
        waited = False
        while True:
            r = lib.bf_udp_next(u, self._cf, self._craw, self._crawlen)
            if r == 1:
                f = self._cf
                return RxFrame(f.id, bool(f.flags & 1), f.dlc, bytes(self._ffi.buffer(f.data, f.len)))
            if r == 2:
                msg = self._decode(bytes(self._ffi.buffer(self._craw[0], self._crawlen[0])))
                if msg is None:
                    continue
                return msg   # type: ignore[return-value]
            if r < 0:
                raise can.CanOperationError(f"udp bus: receive failed: {os.strerror(int(u.err))}")
            if waited or timeout <= 0:
                return None
            waited = True
            w = lib.bf_udp_wait(u, timeout)
            if w < 0:
                err = int(u.err)
                if err == errno.EINTR:
                    return None
                raise can.CanOperationError(f"udp bus: wait failed: {os.strerror(err)}")
            if w == 0:
                return None

    def _recv_internal(self, timeout: Optional[float]) -> tuple[Optional[can.Message], bool]:
        if self._c is not None and self._c.q_at < self._c.q_n:
            # datagrams the C path took from the socket come first (the order on the wire)
            m = self.recv_fast(0.0)
            if m is not None:
                if isinstance(m, RxFrame):
                    m = can.Message(timestamp=time.time(), arbitration_id=m.arbitration_id,
                                    is_extended_id=m.is_extended_id, dlc=m.dlc, data=m.data, is_rx=True)
                return m, False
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
            msg = self._decode(data)
            if msg is None:
                continue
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

    def log_last(self, log: Any) -> None:
        """Logs the frame recv_fast() returned last (an RxFrame) into `log` (bf_log_t *) as received."""
        self._lib.bf_log_frame(log, self._cf, 1)

    @property
    def own_dropped_total(self) -> int:
        return self.own_dropped + (int(self._c.own_dropped) if self._c is not None else 0)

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


class RxFrame:
    """A received classic data frame, as the lockstep driver reads a can.Message (the fast path
    makes no can.Message per frame)."""
    __slots__ = ("arbitration_id", "is_extended_id", "dlc", "data", "timestamp")
    is_remote_frame = False
    is_error_frame = False
    is_fd = False
    is_rx = True
    channel = None

    def __init__(self, arbitration_id: int, is_extended_id: bool, dlc: int, data: bytes) -> None:
        self.arbitration_id = arbitration_id
        self.is_extended_id = is_extended_id
        self.dlc = dlc
        self.data = data
        self.timestamp = 0.0
