"""The agent connection to rcssserver3d: TCP, framing, timeouts, the agent's start-up commands.

Every blocking operation has a deadline: connect (connect_timeout), each message (timeout, a
deadline for the whole message, so a server that drips one byte a second cannot keep us waiting
either) and each send. A dead, stalled or misbehaving server ends in a SimSparkError whose text is
one line; nothing here waits forever.

Bad messages: a frame that arrives complete but does not parse or decode is skipped and counted
(stats.bad_messages); in sync mode it is answered with a bare (syn) so the server keeps cycling
(the joint velocities persist in the server, so skipping one cycle holds the last command). After
`max_bad_in_row` consecutive bad messages, or for any bad message when strict=True, the ParseError
is raised. A length prefix over the limit is always fatal (the stream cannot be resynchronised).
"""
from __future__ import annotations

import select
import socket
import time
from collections import Counter
from dataclasses import dataclass, field

from .perception import Perception, decode, decode_fast
from .sexp import MAX_MESSAGE_BYTES, FrameDecoder, FramingError, ParseError, encode_frame, format_expr, parse

__all__ = ["DEFAULT_HOST", "DEFAULT_PORT", "SimSparkError", "ServerTimeout", "ServerClosed",
           "ConnectFailed", "ProtocolError", "ClientStats", "SimSparkClient"]

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 3100
SCENE = "rsg/agent/nao/nao_hetero.rsg"


class SimSparkError(RuntimeError):
    """Base of the client's errors; str() is one line."""


class ConnectFailed(SimSparkError):
    pass


class ServerTimeout(SimSparkError):
    pass


class ServerClosed(SimSparkError):
    pass


class ProtocolError(SimSparkError):
    pass


@dataclass
class ClientStats:
    messages: int = 0                 # good perceptions decoded
    bad_messages: int = 0             # complete frames that did not parse/decode (skipped)
    dropped: int = 0                  # good perceptions discarded as stale (real-time mode)
    skipped: Counter = field(default_factory=Counter)  # skipped predicates by name (See, hear, ...)
    unknown: int = 0                  # predicates with names outside the known set
    bytes_in: int = 0
    bytes_out: int = 0
    last_error: str | None = None


class SimSparkClient:
    """One agent's TCP connection. Use as a context manager, or call close()."""

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, *, timeout: float = 2.0,
                 connect_timeout: float = 2.0, max_message: int = MAX_MESSAGE_BYTES,
                 strict: bool = False, max_bad_in_row: int = 3) -> None:
        for label, v in (("timeout", timeout), ("connect_timeout", connect_timeout)):
            if not (v > 0 and v < 3600):
                raise ValueError(f"SimSparkClient: {label} must be in (0, 3600) s, got {v!r}")
        if not 0 < port < 65536:
            raise ValueError(f"SimSparkClient: port must be 1..65535, got {port!r}")
        self.host, self.port = host, port
        self.timeout, self.connect_timeout = timeout, connect_timeout
        self.strict, self.max_bad_in_row = strict, max_bad_in_row
        self.sync = False                  # answer bad messages with (syn) (set by the device)
        self.stats = ClientStats()
        self._decoder = FrameDecoder(max_message)
        self._sock: socket.socket | None = None
        self._bad_in_row = 0
        self._last_time: float | None = None

    @property
    def where(self) -> str:
        return f"{self.host}:{self.port}"

    # ------------------------------------------------------------------ connection
    def connect(self) -> None:
        if self._sock is not None:
            return
        try:
            sock = socket.create_connection((self.host, self.port), timeout=self.connect_timeout)
        except socket.timeout:
            raise ConnectFailed(f"simspark: connect to {self.where} timed out after {self.connect_timeout:g} s") from None
        except OSError as e:
            raise ConnectFailed(f"simspark: cannot connect to {self.where}: {e.strerror or e}") from None
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.settimeout(self.timeout)   # bounds sendall(); receives use select with a deadline
        self._sock = sock

    def close(self) -> None:
        if self._sock is not None:
            try:
                self._sock.close()
            finally:
                self._sock = None

    def __enter__(self) -> "SimSparkClient":
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _need_sock(self) -> socket.socket:
        if self._sock is None:
            raise SimSparkError(f"simspark: not connected to {self.where}")
        return self._sock

    # ------------------------------------------------------------------ raw frames
    def send(self, *exprs: str) -> None:
        """Send the expressions as one message (one frame)."""
        payload = "".join(exprs).encode("ascii")
        sock = self._need_sock()
        try:
            sock.sendall(encode_frame(payload))
        except socket.timeout:
            raise ServerTimeout(f"simspark: {self.where} accepted no data for {self.timeout:g} s (send blocked)") from None
        except OSError as e:
            raise ServerClosed(f"simspark: sending to {self.where} failed: {e.strerror or e}") from None
        self.stats.bytes_out += len(payload) + 4

    def _fill(self, deadline: float | None) -> bool:
        """Read what the socket has; wait until `deadline` (None: don't wait). False: nothing came."""
        sock = self._need_sock()
        wait = 0.0 if deadline is None else max(0.0, deadline - time.monotonic())
        r, _, _ = select.select([sock], [], [], wait)
        if not r:
            return False
        try:
            data = sock.recv(65536)
        except (ConnectionResetError, OSError) as e:
            raise ServerClosed(f"simspark: connection to {self.where} failed: {e.strerror or e}"
                               f"{self._context()}") from None
        if not data:
            partial = f", mid-message ({self._decoder.describe_pending()})" if self._decoder.pending else ""
            raise ServerClosed(f"simspark: {self.where} closed the connection{partial}{self._context()}")
        self.stats.bytes_in += len(data)
        self._decoder.feed(data)
        return True

    def _context(self) -> str:
        t = "none yet" if self._last_time is None else f"t={self._last_time:.2f}"
        return f" after {self.stats.messages} message(s), last {t}"

    def recv_payload(self, timeout: float | None = None, *, deadline: float | None = None) -> bytes:
        """The next complete frame's payload, within `timeout` (default: the client's) seconds, or by
        the monotonic `deadline` of a caller whose own limit was `timeout`."""
        limit = self.timeout if timeout is None else timeout
        if deadline is None:
            deadline = time.monotonic() + limit
        while True:
            frame = self._next_frame()
            if frame is not None:
                return frame
            if time.monotonic() >= deadline:
                partial = f" (stuck mid-message: {self._decoder.describe_pending()})" if self._decoder.pending else ""
                raise ServerTimeout(f"simspark: no message from {self.where} within {limit:g} s{partial}"
                                    f"{self._context()}")
            self._fill(deadline)

    def poll_payload(self) -> bytes | None:
        """A complete frame if one has already arrived, without waiting."""
        frame = self._next_frame()
        while frame is None and self._fill(None):
            frame = self._next_frame()
        return frame

    def _next_frame(self) -> bytes | None:
        try:
            return self._decoder.next_frame()
        except FramingError as e:
            raise ProtocolError(f"simspark: {self.where}: {e}") from None

    # ------------------------------------------------------------------ perceptions
    def _accept(self, payload: bytes) -> Perception | None:
        """Decode a payload; None (counted) for a bad one unless that is fatal."""
        try:
            # the server's own shape by the fast path; anything else by the strict parser (perception.py)
            p = decode_fast(payload) or decode(parse(payload))
        except ParseError as e:
            self.stats.bad_messages += 1
            self._bad_in_row += 1
            self.stats.last_error = f"bad message #{self.stats.messages + self.stats.bad_messages}: {e}"
            if self.strict or self._bad_in_row >= self.max_bad_in_row:
                more = "" if self.strict else f" ({self._bad_in_row} bad messages in a row)"
                raise ProtocolError(f"simspark: {self.where}: bad message: {e}{more}{self._context()}") from None
            if self.sync:
                self.send("(syn)")   # keep the server cycling; it keeps the last velocities
            return None
        self._bad_in_row = 0
        self.stats.messages += 1
        self.stats.skipped.update(p.skipped)
        self.stats.unknown += p.unknown
        self._last_time = p.time
        return p

    def recv(self, timeout: float | None = None) -> Perception:
        """The next good perception; bad ones are skipped and counted (see the module doc)."""
        limit = self.timeout if timeout is None else timeout
        deadline = time.monotonic() + limit
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise ServerTimeout(f"simspark: no valid message from {self.where} within {limit:g} s"
                                    f"{self._context()}; last problem: {self.stats.last_error}")
            p = self._accept(self.recv_payload(limit, deadline=deadline))
            if p is not None:
                return p

    def poll(self) -> Perception | None:
        """A good perception that has already arrived, or None; never waits."""
        while (payload := self.poll_payload()) is not None:
            p = self._accept(payload)
            if p is not None:
                return p
        return None

    def recv_latest(self, timeout: float | None = None) -> Perception:
        """Wait for a perception, then drain those already queued; returns the newest (real-time mode)."""
        p = self.recv(timeout)
        while (q := self.poll()) is not None:
            self.stats.dropped += 1
            p = q
        return p

    # ------------------------------------------------------------------ agent commands
    def scene(self, robot_type: int = 0) -> None:
        if robot_type not in range(5):
            raise ValueError(f"robot type must be 0..4, got {robot_type!r}")
        self.send(format_expr("scene", SCENE, robot_type))

    def init(self, unum: int = 0, team: str = "cpgwalk", *, syn: bool = True) -> None:
        if not 0 <= unum <= 11:
            raise ValueError(f"unum must be 0..11 (0: the server assigns one), got {unum!r}")
        format_expr("teamname", team)  # validates the name as one atom
        self.send(f"(init (unum {unum})(teamname {team}))" + ("(syn)" if syn else ""))

    @staticmethod
    def beam_expr(x: float, y: float, deg: float) -> str:
        return format_expr("beam", float(x), float(y), float(deg))
