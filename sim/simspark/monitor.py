"""The server's ground truth: a client of rcssserver3d's monitor port (3200) that reads the torso's
true pose from the scene stream, and sends the trainer commands (play mode, agent and ball moves).

The stream (spark/plugin/sparkmonitor, rcssserver3d 0.7.3): every `$monitorStep` (0.04 s by
default) one message, framed like the agent protocol (4-byte big-endian length + ASCII):

    ((FieldLength 30)...(play_modes BeforeKickOff ...)(time 0)(half 1)...(play_mode 0))(RSG 0 1)(<scene>)
    ((time 12.34)(play_mode 3))(RDS 0 1)(<scene>)

RSG is a full scene, sent on connect and whenever the scene changes (an agent comes or goes); RDS
is a delta with the same tree. The scene lists the transform (`nd TRF`), mesh and light nodes in
tree order; in a delta every node is there, as a bare `(nd ...)`, but a transform carries its
`(SLT m0 .. m15)` (local 4x4, column-major, 6 significant digits) only when an element changed by
more than 0.005 since it was last sent. The header gives the game time (s; it stands still before
kick-off) and the play mode (an index into play_modes) when it changed.

The torso: the body transform above the NAO's torso mesh (`models/naobody<type>.obj`: the mesh hangs
in a transform that only turns the model, and that transform in the body's). Its frame is the
server's torso frame: x to the robot's right, y forward, z up; heading is the direction of +y from
field +x, as our simulator's. With several NAOs in the scene the newest (last in the tree) is ours.

Reading: a full scene is parsed by the strict, bounded parser (sexp.parse) and locates the torso's
chain of transforms; a delta is read by a fast path that finds the k-th `(nd` of the chain and its
SLT (a delta whose node count differs from the full scene's is refused and a full state requested).
TCP: Nagle on the server plus delayed ACKs here can hold monitor data for ~40 ms of wall time, so
TCP_QUICKACK is set again after every receive; `drain()` reads until the stream is quiet, which
in sync mode (the server waits for our agent) means every frame of the cycles run so far is in.

Trainer commands (rcssserver3d's TrainerCommandParser, processed at the start of the server's next
monitor cycle): `(playMode PlayOn)`, `(agent (unum N) (team Left) (move X Y Z DEG))` (a move sets
the torso's rotation to a turn of DEG about z: DEG = heading - 90), `(ball (pos X Y Z))`,
`(time T)`, `(reqfullstate)`.
"""
from __future__ import annotations

import math
import re
import select
import socket
import time
from dataclasses import dataclass, field
from typing import Callable, Optional

from .sexp import MAX_MESSAGE_BYTES, FrameDecoder, FramingError, Node, ParseError, encode_frame, parse

__all__ = ["DEFAULT_MONITOR_PORT", "MonitorError", "TorsoTruth", "SceneIndex", "MonitorClient",
           "index_full_scene", "read_delta", "read_delta_strict", "compose", "FIELD_LENGTH", "FIELD_WIDTH"]

DEFAULT_MONITOR_PORT = 3200
FIELD_LENGTH, FIELD_WIDTH = 30.0, 20.0      # m (the full scene's header says so too)
_TORSO_MESH = re.compile(r"models/naobody\d*\.obj\Z")
_ND = b"(nd"
_SLT_AT = re.compile(rb"\(nd(?: TRF)? \(SLT ((?:[-+0-9.eE]+ ){15}[-+0-9.eE]+)\)")
_ENV_ITEM = re.compile(rb"\((time|play_mode|half) ([-+0-9.eE]+)\)")
_NUM = re.compile(r"[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][-+]?[0-9]+)?\Z")


class MonitorError(RuntimeError):
    """str() is one line."""


@dataclass(frozen=True)
class TorsoTruth:
    frame: int                                 # monitor message number since connect (0 = first)
    game_time: Optional[float]                 # s, the header's game time
    play_mode: Optional[str]
    pos: tuple[float, float, float]            # m, field frame (x along the field, y across, z up)
    rot: tuple[float, ...]                     # 3x3 row-major: columns = torso x (right), y (forward), z (up)

    @property
    def heading_deg(self) -> float:
        """Direction of the torso's forward axis (+y) on the ground, deg from field +x (CCW +)."""
        r = self.rot
        return math.degrees(math.atan2(r[4], r[1]))

    @property
    def tilt_deg(self) -> float:
        """Angle between the torso's z axis and the vertical."""
        return math.degrees(math.acos(max(-1.0, min(1.0, self.rot[8]))))


@dataclass
class SceneIndex:
    """Where the torso is in the scene tree of the last full scene."""
    nodes: int                                 # number of (nd ...) nodes
    chain: tuple[int, ...] = ()                # ordinals of the transforms from the root to the torso
    local: dict[int, tuple[float, ...]] = field(default_factory=dict)   # ordinal -> its last SLT (16)
    torsos: int = 0                            # NAO torso meshes found (0: no agent yet)
    play_modes: tuple[str, ...] = ()


def _floats(items: list, where: int, what: str) -> tuple[float, ...]:
    out = []
    for a in items:
        if not isinstance(a, str) or _NUM.match(a) is None:
            raise ParseError(f"{what}: not a number ({a if isinstance(a, str) else 'a list'})", where)
        out.append(float(a))
    return tuple(out)


def index_full_scene(payload: bytes) -> tuple[SceneIndex, dict[str, str]]:
    """Locate the torso in a full scene (strict parse); also returns the header's items as text."""
    tops = parse(payload)
    if len(tops) != 3 or tops[1].head != "RSG":
        raise ParseError("a full scene is (header)(RSG 0 1)(scene)", 0)
    env: dict[str, str] = {}
    play_modes: tuple[str, ...] = ()
    for item in tops[0]:
        if isinstance(item, Node) and item.head is not None:
            if item.head == "play_modes":
                play_modes = tuple(a for a in item[1:] if isinstance(a, str))
            elif len(item) == 2 and isinstance(item[1], str):
                env[item.head] = item[1]
    parent: list[int] = []
    kind: list[str] = []
    local: dict[int, tuple[float, ...]] = {}
    meshes: list[int] = []
    # iterative pre-order walk: the order of the (nd occurrences in the text
    stack: list[tuple[Node, int]] = [(n, -1) for n in reversed(tops[2])]
    while stack:
        node, par = stack.pop()
        if not isinstance(node, Node) or node.head != "nd":
            continue
        k = len(parent)
        parent.append(par)
        kd = node[1] if len(node) > 1 and isinstance(node[1], str) else ""
        kind.append(kd)
        children: list[Node] = []
        for it in node[1:]:
            if not isinstance(it, Node):
                continue
            if it.head == "nd":
                children.append(it)
            elif it.head == "SLT" and kd == "TRF":
                if len(it) != 17:
                    raise ParseError(f"SLT has {len(it) - 1} values, needs 16", it.offset)
                local[k] = _floats(it[1:], it.offset, "SLT")
            elif it.head == "load" and len(it) > 1 and isinstance(it[1], str) and _TORSO_MESH.match(it[1]):
                meshes.append(k)
        stack.extend((c, k) for c in reversed(children))
    idx = SceneIndex(nodes=len(parent), local=local, torsos=len(meshes), play_modes=play_modes)
    if meshes:
        mesh = meshes[-1]
        body = parent[parent[mesh]] if parent[mesh] >= 0 else -1
        if body < 0 or kind[body] != "TRF" or kind[parent[mesh]] != "TRF":
            raise ParseError("the torso mesh does not hang in two transforms", 0)
        chain = []
        k = body
        while k >= 0:
            if kind[k] == "TRF":
                chain.append(k)
            k = parent[k]
        idx.chain = tuple(reversed(chain))
        for c in idx.chain:
            if c not in local:
                raise ParseError(f"transform node {c} of the torso's chain has no SLT in a full scene", 0)
    return idx, env


_SLT_PIECE = re.compile(rb"(?: TRF)? \(SLT ((?:[-+0-9.eE]+ ){15}[-+0-9.eE]+)\)")


def read_delta(payload: bytes, idx: SceneIndex) -> tuple[dict[int, tuple[float, ...]], dict[str, str]]:
    """Fast path for a delta: the SLTs present for the chain's transforms, and the header's items.
    Raises ParseError when the delta does not have the full scene's shape."""
    head_end = payload.find(b"(RDS 0 1)")
    if head_end < 0 or not payload.startswith(b"("):
        raise ParseError("not a scene delta (no (RDS 0 1))", 0)
    n = payload.count(_ND)
    if n != idx.nodes:
        raise ParseError(f"delta has {n} nodes, the full scene {idx.nodes}", head_end)
    env = {m.group(1).decode(): m.group(2).decode() for m in _ENV_ITEM.finditer(payload, 0, head_end)}
    found: dict[int, tuple[float, ...]] = {}
    if idx.chain:
        # pieces[k + 1] is what follows the k-th "(nd" (one C-level split, not a search per node)
        pieces = payload[head_end:].split(_ND, idx.chain[-1] + 1)
        for k in idx.chain:
            piece = pieces[k + 1]
            m = _SLT_PIECE.match(piece)
            if m is None:
                if piece.startswith((b" (SLT", b" TRF (SLT")):
                    raise ParseError("SLT: not 16 numbers", head_end)
                continue
            try:
                vals = tuple(float(v) for v in m.group(1).split())
            except ValueError:
                raise ParseError("SLT: not a number", head_end) from None
            if not math.isfinite(sum(vals)):
                raise ParseError("SLT: not finite", head_end)
            found[k] = vals
    return found, env


def read_delta_strict(payload: bytes, idx: SceneIndex) -> tuple[dict[int, tuple[float, ...]], dict[str, str]]:
    """The reference for read_delta: the same result from the strict parser and a tree walk."""
    tops = parse(payload)
    if len(tops) != 3 or tops[1].head != "RDS":
        raise ParseError("a scene delta is (header)(RDS 0 1)(scene)", 0)
    env = {it.head: it[1] for it in tops[0] if isinstance(it, Node) and it.head in ("time", "play_mode", "half")
           and len(it) == 2 and isinstance(it[1], str)}
    found: dict[int, tuple[float, ...]] = {}
    want = set(idx.chain)
    k = 0
    stack: list[Node] = list(reversed(tops[2]))
    while stack:
        node = stack.pop()
        if not isinstance(node, Node) or node.head != "nd":
            continue
        if k in want:
            for it in node[1:]:
                if isinstance(it, Node) and it.head == "SLT":
                    if len(it) != 17:
                        raise ParseError(f"SLT has {len(it) - 1} values, needs 16", it.offset)
                    found[k] = _floats(it[1:], it.offset, "SLT")
        k += 1
        stack.extend(reversed([it for it in node[1:] if isinstance(it, Node) and it.head == "nd"]))
    if k != idx.nodes:
        raise ParseError(f"delta has {k} nodes, the full scene {idx.nodes}", 0)
    return found, env


def compose(chain: tuple[int, ...], local: dict[int, tuple[float, ...]]) -> tuple[tuple[float, float, float], tuple[float, ...]]:
    """World pose of the chain's last transform: the product of the column-major 4x4 locals."""
    r0, r1, r2, r3, r4, r5, r6, r7, r8 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0   # row-major 3x3
    t0 = t1 = t2 = 0.0
    for k in chain:
        m = local[k]
        # column-major: element (row i, col j) = m[4 j + i]; translation m[12..14]
        a0, a1, a2, a3, a4, a5, a6, a7, a8 = m[0], m[4], m[8], m[1], m[5], m[9], m[2], m[6], m[10]
        x, y, z = m[12], m[13], m[14]
        t0, t1, t2 = (t0 + r0 * x + r1 * y + r2 * z, t1 + r3 * x + r4 * y + r5 * z, t2 + r6 * x + r7 * y + r8 * z)
        r0, r1, r2, r3, r4, r5, r6, r7, r8 = (
            r0 * a0 + r1 * a3 + r2 * a6, r0 * a1 + r1 * a4 + r2 * a7, r0 * a2 + r1 * a5 + r2 * a8,
            r3 * a0 + r4 * a3 + r5 * a6, r3 * a1 + r4 * a4 + r5 * a7, r3 * a2 + r4 * a5 + r5 * a8,
            r6 * a0 + r7 * a3 + r8 * a6, r6 * a1 + r7 * a4 + r8 * a7, r6 * a2 + r7 * a5 + r8 * a8)
    return (t0, t1, t2), (r0, r1, r2, r3, r4, r5, r6, r7, r8)


class MonitorClient:
    """A monitor connection. Use as a context manager, or call close(). Never waits unbounded."""

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_MONITOR_PORT, *, timeout: float = 2.0,
                 connect_timeout: float = 2.0, max_history: int = 2_000_000) -> None:
        for label, v in (("timeout", timeout), ("connect_timeout", connect_timeout)):
            if not (0 < v < 3600):
                raise ValueError(f"MonitorClient: {label} must be in (0, 3600) s, got {v!r}")
        if not 0 < port < 65536:
            raise ValueError(f"MonitorClient: port must be 1..65535, got {port!r}")
        self.host, self.port, self.timeout, self.connect_timeout = host, port, timeout, connect_timeout
        self._sock: Optional[socket.socket] = None
        self._dec = FrameDecoder(MAX_MESSAGE_BYTES)
        self.index: Optional[SceneIndex] = None
        self.frames = 0                  # messages read
        self.full_frames = 0
        self.bad_frames = 0
        self.last_error: Optional[str] = None
        self.game_time: Optional[float] = None
        self.play_mode: Optional[str] = None
        self.latest: Optional[TorsoTruth] = None
        self.history: list[TorsoTruth] = []
        self.max_history = max_history
        self.on_truth: Optional[Callable[[TorsoTruth], None]] = None
        self._bad_in_row = 0
        self._asked_full = False

    @property
    def where(self) -> str:
        return f"{self.host}:{self.port}"

    # ------------------------------------------------------------------ connection
    def connect(self) -> None:
        if self._sock is not None:
            return
        try:
            s = socket.create_connection((self.host, self.port), timeout=self.connect_timeout)
        except socket.timeout:
            raise MonitorError(f"monitor: connect to {self.where} timed out after {self.connect_timeout:g} s") from None
        except OSError as e:
            raise MonitorError(f"monitor: cannot connect to {self.where}: {e.strerror or e}") from None
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._quickack(s)
        s.settimeout(self.timeout)
        self._sock = s

    @staticmethod
    def _quickack(s: socket.socket) -> None:
        if hasattr(socket, "TCP_QUICKACK"):      # Linux; it is cleared by the kernel, so set after every read
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_QUICKACK, 1)

    def close(self) -> None:
        if self._sock is not None:
            try:
                self._sock.close()
            finally:
                self._sock = None

    def __enter__(self) -> "MonitorClient":
        self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _need(self) -> socket.socket:
        if self._sock is None:
            raise MonitorError(f"monitor: not connected to {self.where}")
        return self._sock

    # ------------------------------------------------------------------ commands
    def send(self, *exprs: str) -> None:
        s = self._need()
        try:
            s.sendall(encode_frame("".join(exprs)))
        except socket.timeout:
            raise MonitorError(f"monitor: {self.where} accepted no data for {self.timeout:g} s") from None
        except OSError as e:
            raise MonitorError(f"monitor: sending to {self.where} failed: {e.strerror or e}") from None

    def request_full_state(self) -> None:
        self.send("(reqfullstate)")

    @staticmethod
    def _num(v: float) -> str:
        if not math.isfinite(v):
            raise ValueError(f"monitor: non-finite value {v!r}")
        return f"{v:.6f}"

    @staticmethod
    def move_agent_expr(unum: int, team: str, x: float, y: float, z: float, heading_deg: float) -> str:
        """Place agent `unum` of `team` ("Left"/"Right") with its torso at (x, y, z), upright, facing
        heading_deg from field +x (the torso's +y axis; the move's angle is heading - 90)."""
        if team not in ("Left", "Right"):
            raise ValueError(f"team must be Left or Right, got {team!r}")
        n = MonitorClient._num
        return (f"(agent (unum {int(unum)}) (team {team}) (move {n(x)} {n(y)} {n(z)} "
                f"{n(heading_deg - 90.0)}))")

    @staticmethod
    def ball_expr(x: float, y: float, z: float = 0.042) -> str:
        n = MonitorClient._num
        return f"(ball (pos {n(x)} {n(y)} {n(z)}) (vel 0 0 0))"

    @staticmethod
    def play_mode_expr(mode: str) -> str:
        if not re.fullmatch(r"[A-Za-z_]+", mode):
            raise ValueError(f"not a play mode name: {mode!r}")
        return f"(playMode {mode})"

    @staticmethod
    def time_expr(t: float) -> str:
        if not (math.isfinite(t) and t >= 0):
            raise ValueError(f"game time must be >= 0, got {t!r}")
        return f"(time {t:.6f})"

    # ------------------------------------------------------------------ reading
    def _read(self, wait: float) -> bool:
        """Read what the socket has, waiting up to `wait` s for the first byte. False: nothing came."""
        s = self._need()
        r, _, _ = select.select([s], [], [], max(0.0, wait))
        if not r:
            return False
        try:
            data = s.recv(1 << 20)
        except OSError as e:
            raise MonitorError(f"monitor: connection to {self.where} failed: {e.strerror or e}") from None
        if not data:
            raise MonitorError(f"monitor: {self.where} closed the connection after {self.frames} message(s)")
        self._quickack(s)
        self._dec.feed(data)
        return True

    def _frames(self) -> int:
        n = 0
        while True:
            try:
                payload = self._dec.next_frame()
            except FramingError as e:
                raise MonitorError(f"monitor: {self.where}: {e}") from None
            if payload is None:
                return n
            self._take(payload)
            n += 1

    def poll(self) -> int:
        """Process every complete message that has arrived; never waits. Returns how many."""
        n = self._frames()
        while self._read(0.0):
            n += self._frames()
        return n

    def wait(self, pred: Callable[[], bool], timeout: float, what: str) -> None:
        """Read until pred() holds, at most `timeout` s; MonitorError (one line) otherwise."""
        deadline = time.monotonic() + timeout
        self.poll()
        while not pred():
            left = deadline - time.monotonic()
            if left <= 0:
                raise MonitorError(f"monitor: {what} not seen within {timeout:g} s ({self.frames} message(s) from "
                                   f"{self.where}; last problem: {self.last_error})")
            if self._read(left):
                self._frames()

    def drain(self, quiet: float = 0.06, timeout: float = 1.0) -> int:
        """Read until nothing arrives for `quiet` s (at most `timeout` s). With the server waiting for
        our agent (sync mode) that is every frame of the cycles it has run."""
        deadline = time.monotonic() + timeout
        n = self.poll()
        while time.monotonic() < deadline:
            if not self._read(min(quiet, max(0.0, deadline - time.monotonic()))):
                break
            n += self._frames()
        return n

    def _take(self, payload: bytes) -> None:
        k = self.frames
        self.frames += 1
        try:
            if payload.find(b"(RSG 0 1)") >= 0:
                idx, env = index_full_scene(payload)
                self.index = idx
                self.full_frames += 1
                self._asked_full = False
                local = idx.local
            else:
                if self.index is None:
                    return              # deltas before the first full scene: nothing to anchor them
                found, env = read_delta(payload, self.index)
                local = self.index.local
                local.update(found)
        except ParseError as e:
            self.bad_frames += 1
            self._bad_in_row += 1
            self.last_error = f"message {k}: {e}"
            if self._bad_in_row >= 3:
                raise MonitorError(f"monitor: {self.where}: 3 bad messages in a row, last: {e}") from None
            if not self._asked_full and self._sock is not None:
                self.request_full_state()    # resynchronise the tree
                self._asked_full = True
            return
        self._bad_in_row = 0
        if "time" in env:
            try:
                self.game_time = float(env["time"])
            except ValueError:
                pass
        if "play_mode" in env and self.index is not None:
            try:
                i = int(env["play_mode"])
                self.play_mode = self.index.play_modes[i] if 0 <= i < len(self.index.play_modes) else str(i)
            except ValueError:
                pass
        idx = self.index
        if idx is None or not idx.chain:
            return
        pos, rot = compose(idx.chain, local)
        tr = TorsoTruth(k, self.game_time, self.play_mode, pos, rot)
        self.latest = tr
        if len(self.history) < self.max_history:
            self.history.append(tr)
        if self.on_truth is not None:
            self.on_truth(tr)
