"""A fake rcssserver3d for testing the SimSpark client without the real server.

It listens on 127.0.0.1 (ephemeral port), speaks the length-prefixed S-expression protocol, and
plays a NAO built from the recorded messages (tests/simspark/recordings/): the first message after
`scene` is the recorded one verbatim; later messages follow the recorded layout (time, GS, GYR, ACC,
HJ in scene-tree order, See every 3rd cycle, FRP before the ankle-roll joint) with the joint angles
of a kinematic joint model: each hinge moves at the commanded velocity (rad/s, clamped to
6.1395 rad/s, kept until changed, ignored while the joint is at or beyond a stop, stopped at the
limits), printed in degrees with 2 decimals. The model is checked against the recorded (he1 1.0)
trace in the tests before it is used as an oracle.

Cycle order as in the real server (sim/reference/physics.json "cycle_order"): realise the actions
received so far, send the perception computed at the end of the previous cycle, step, compute the
next perception. So a command sent in reply to the message stamped T first shows at T + 0.04.

Modes:
- "sync": message n is sent once a (syn) has arrived after message n-2 was sent (so the server
  runs one message ahead of an agent that stops answering, then blocks, as recorded; the first
  `free_cycles` cycles need no syn); it then waits up to `grace` seconds for a (syn) sent after
  message n-1, which stands for the physics step time in which a prompt agent's reply reaches the
  real server before its next cycle starts.
- "realtime": a cycle every `period` wall seconds, whatever the agent does.

Misbehaviour (`misbehave`, at message index `misbehave_at`): truncated_frame (half a payload, then
close), truncated_stall (half a payload, then silence), truncated_sexp (a complete frame whose
S-expression is cut), unknown_predicate (two extra predicates), garbage (random bytes), close,
stall (silence, connection kept open), oversize (a length prefix of 2^31 - 1), slow_drip (one byte
every 50 ms); `misbehave_count` consecutive messages misbehave.

Everything the agent sends is checked by an independent regex reader (not the client's parser)
and recorded in `frames`; violations go to `errors`. Always stop() it (it is a context manager).
"""
from __future__ import annotations

import math
import random
import re
import select
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from tests.simspark.recordings import recorded_messages

DT = 0.02
VMAX = 6.1395
MISBEHAVIOURS = ("truncated_frame", "truncated_stall", "truncated_sexp", "unknown_predicate", "garbage",
                 "close", "stall", "oversize", "slow_drip")

# Perceptor, effector, limits (deg) of the type-0 NAO, in message order; typed again here from the
# reference README's joint table, independently of sim/simspark/joints.py.
_ARMS_HEAD = [("hj1", "he1", -120, 120), ("hj2", "he2", -45, 45)]
_ARMS = [("raj1", "rae1", -120, 120), ("raj2", "rae2", -95, 1), ("raj3", "rae3", -120, 120),
         ("raj4", "rae4", -1, 90), ("laj1", "lae1", -120, 120), ("laj2", "lae2", -1, 95),
         ("laj3", "lae3", -120, 120), ("laj4", "lae4", -90, 1)]
_RLEG = [("rlj1", "rle1", -90, 1), ("rlj2", "rle2", -45, 25), ("rlj3", "rle3", -25, 100),
         ("rlj4", "rle4", -130, 1), ("rlj5", "rle5", -45, 75), ("rlj6", "rle6", -25, 45)]
_LLEG = [("llj1", "lle1", -90, 1), ("llj2", "lle2", -25, 45), ("llj3", "lle3", -25, 100),
         ("llj4", "lle4", -130, 1), ("llj5", "lle5", -45, 75), ("llj6", "lle6", -45, 25)]
_TOES = {"r": ("rlj7", "rle7", -1, 70), "l": ("llj7", "lle7", -1, 70)}

_UNKNOWN = b"(XYZ (n foo) (v 1 2 3))(AgentState (temp 48) (battery 75))"
_HEADER = struct.Struct(">I")

# The agent's commands, read with plain regexes (flat lists only, plus init's two sub-lists).
_FLAT = re.compile(r"\(\s*([A-Za-z][A-Za-z0-9_]*)((?:\s+[^()\s]+)*)\s*\)")
_INIT = re.compile(r"\(\s*init\s*\(\s*unum\s+([0-9]+)\s*\)\s*\(\s*teamname\s+([^()\s]+)\s*\)\s*\)")
_NUM = re.compile(r"[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)\Z")


@dataclass
class Sent:
    index: int                 # message number, 0 = the first after scene
    time: float                # the (time (now T)) it carries (T is None for garbage)
    angles_deg: dict[str, float]   # the HJ values as printed (deg, 2 decimals)
    payload: bytes
    kind: str = "normal"       # or the misbehaviour


@dataclass
class Frame:
    text: str
    after_msg: int             # index of the newest message sent when this frame arrived (-1: none)
    commands: list[tuple[str, tuple[str, ...]]] = field(default_factory=list)

    def effectors(self) -> dict[str, float]:
        return {h: float(a[0]) for h, a in self.commands if h not in ("scene", "init", "beam", "syn", "say", "pass")}

    @property
    def has_syn(self) -> bool:
        return any(h == "syn" for h, _ in self.commands)


class FakeServer:
    def __init__(self, *, mode: str = "sync", period: float = DT, grace: float = 0.2, free_cycles: int = 5,
                 robot_type: int = 0, misbehave: str | None = None, misbehave_at: int = 10,
                 misbehave_count: int = 1, script: list[bytes] | None = None, accept_timeout: float = 10.0,
                 max_messages: int = 100_000, seed: int = 1, port: int = 0) -> None:
        if mode not in ("sync", "realtime"):
            raise ValueError(f"mode must be sync or realtime, got {mode!r}")
        if misbehave is not None and misbehave not in MISBEHAVIOURS:
            raise ValueError(f"unknown misbehaviour {misbehave!r}")
        self.mode, self.period, self.grace, self.free_cycles = mode, period, grace, free_cycles
        self.robot_type, self.misbehave, self.misbehave_at = robot_type, misbehave, misbehave_at
        self.misbehave_count = misbehave_count
        self.script, self.accept_timeout, self.max_messages = script, accept_timeout, max_messages
        self._rng = random.Random(seed)
        rec = recorded_messages()
        stem = "type4" if robot_type == 4 else "realtime"
        self._rec_scene = rec[f"{stem}:scene"]
        self._rec_init = rec[f"{stem}:init"].decode()
        self._rec_stand = rec[f"{stem}:standing"].decode()
        self._see = re.search(r"\(See .*?\)\)\)(?=\(HJ)", self._rec_init).group(0)  # vision block
        self._frp = {m.group(1): m.group(0) for m in
                     re.finditer(r"\(FRP \(n (\w+)\) \(c [^()]*\) \(f [^()]*\)\)", self._rec_stand)}
        self.joints = list(_ARMS_HEAD + _ARMS + _RLEG + _LLEG)
        if robot_type == 4:
            self.joints += [_TOES["r"], _TOES["l"]]
        self.limits = {p: (math.radians(lo), math.radians(hi)) for p, _, lo, hi in self.joints}
        self.eff_to_joint = {e: p for p, e, _, _ in self.joints}
        self.q = {p: 0.0 for p, _, _, _ in self.joints}   # rad
        self.v = {p: 0.0 for p, _, _, _ in self.joints}   # rad/s in the hinge motor
        self.sim_time = float(re.search(rb"\(now ([0-9.]+)\)", self._rec_scene).group(1))
        # observable record
        self.sent: list[Sent] = []
        self.frames: list[Frame] = []
        self.errors: list[str] = []
        self.hangup: str | None = None
        self.syns = 0
        self.last_syn_msg = -1     # index of the newest message sent when the latest (syn) arrived
        self.scene: str | None = None
        self.init: tuple[int, str] | None = None
        self.beam: tuple[float, float, float] | None = None
        self._gs_unum_pending = False
        self._queue: list[tuple[str, tuple[str, ...]]] = []
        self._rx = bytearray()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._listen = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listen.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._listen.bind(("127.0.0.1", port))   # 0: an ephemeral port (tests); loopback only
        self._listen.listen(1)
        self.port: int = self._listen.getsockname()[1]
        self._conn: socket.socket | None = None
        self._thread = threading.Thread(target=self._run, name="fake-rcssserver3d", daemon=True)
        self.finished = threading.Event()

    # ---------------------------------------------------------------- lifecycle
    def start(self) -> "FakeServer":
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        self._stop.set()
        self._thread.join(timeout)
        for s in (self._conn, self._listen):
            try:
                if s is not None:
                    s.close()
            except OSError:
                pass
        if self._thread.is_alive():
            raise RuntimeError("fake server thread did not stop within 5 s")

    def __enter__(self) -> "FakeServer":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ---------------------------------------------------------------- thread
    def _run(self) -> None:
        try:
            conn = self._accept()
            if conn is None:
                return
            self._conn = conn
            self._serve(conn)
        except (ConnectionResetError, BrokenPipeError) as e:
            self.hangup = f"agent hung up: {e}"          # the agent closing its end is a normal finish
        except OSError as e:
            if not self._stop.is_set():
                self.errors.append(f"connection: {e}")
        except Exception as e:  # noqa: BLE001 - recorded for the test to see
            self.errors.append(f"fake server crashed: {e!r}")
        finally:
            self.finished.set()

    def _accept(self) -> socket.socket | None:
        deadline = time.monotonic() + self.accept_timeout
        while not self._stop.is_set() and time.monotonic() < deadline:
            r, _, _ = select.select([self._listen], [], [], 0.05)
            if r:
                conn, _ = self._listen.accept()
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                return conn
        return None

    def _pump(self, conn: socket.socket, timeout: float) -> bool:
        """Read whatever arrives within timeout; False when the agent closed the connection."""
        r, _, _ = select.select([conn], [], [], max(timeout, 0.0))
        if not r:
            return True
        data = conn.recv(65536)
        if not data:
            return False
        self._rx += data
        while len(self._rx) >= 4:
            (n,) = _HEADER.unpack_from(self._rx)
            if n > 65536:
                self.errors.append(f"agent frame length {n} is absurd")
                self._rx.clear()
                return False
            if len(self._rx) < 4 + n:
                break
            payload = bytes(self._rx[4:4 + n])
            del self._rx[:4 + n]
            self._receive(payload)
        return True

    def _wait(self, conn: socket.socket, until: Callable[[], bool], deadline: float) -> bool:
        """Pump until `until()` or the deadline; False if the agent hung up or we are stopped."""
        while not self._stop.is_set():
            if until():
                return True
            left = deadline - time.monotonic()
            if left <= 0:
                return True
            if not self._pump(conn, min(left, 0.02)):
                return False
        return False

    def _serve(self, conn: socket.socket) -> None:
        # 1. nothing happens until the agent has sent its scene
        if not self._wait(conn, lambda: self.scene is not None, time.monotonic() + self.accept_timeout):
            return
        if self.scene is None:
            self.errors.append("no scene command within the accept timeout")
            return
        pending = self._rec_scene if self.script is None else self.script[0]
        next_deadline = time.monotonic()
        while not self._stop.is_set() and len(self.sent) < self.max_messages:
            n_sent = len(self.sent)
            # 2. wait for the cycle to start
            if self.mode == "sync":
                # one message ahead: message n needs a (syn) that arrived after message n-2 was sent
                if n_sent >= self.free_cycles:
                    ok = self._wait(conn, lambda: self.last_syn_msg >= len(self.sent) - 2, time.monotonic() + 3600)
                    if not ok:
                        return
                # ... and a prompt agent's answer to message n-1 is realised in this cycle
                if not self._wait(conn, lambda: self.last_syn_msg >= len(self.sent) - 1,
                                  time.monotonic() + self.grace):
                    return
            else:
                next_deadline += self.period
                if not self._wait(conn, lambda: False, next_deadline):
                    return
            if self._stop.is_set():
                return
            # 3. realise the actions received so far
            self._realize()
            # 4. send the perception computed at the end of the previous cycle (or misbehave)
            outcome = self._send(conn, n_sent, pending)
            if outcome == "closed":
                return
            if outcome == "silent":
                # stalled on purpose: keep reading (so the agent's sends never block) until stopped
                while not self._stop.is_set() and self._pump(conn, 0.05):
                    pass
                return
            # 5. step and compute the next perception
            self._step()
            idx = n_sent + 1
            if self.script is not None:
                if idx >= len(self.script):
                    while not self._stop.is_set() and self._pump(conn, 0.05):
                        pass
                    return
                pending = self.script[idx]
            else:
                pending = self._perception(idx).encode()

    # ---------------------------------------------------------------- protocol
    def _send(self, conn: socket.socket, idx: int, payload: bytes) -> str:
        """Send message idx (or misbehave); "ok", "silent" (send nothing more) or "closed"."""
        on = self.misbehave is not None and self.misbehave_at <= idx < self.misbehave_at + self.misbehave_count
        kind = self.misbehave if on else "normal"
        angles = {}
        for m in re.finditer(rb"\(HJ \(n (\w+)\) \(ax ([-0-9.]+)\)\)", payload):
            angles[m.group(1).decode()] = float(m.group(2))
        t = re.search(rb"\(now ([-0-9.]+)\)", payload)
        rec = Sent(idx, float(t.group(1)) if t else math.nan, angles, payload, kind)
        if kind == "normal":
            data = _HEADER.pack(len(payload)) + payload
        elif kind == "truncated_frame" or kind == "truncated_stall":
            data = _HEADER.pack(len(payload)) + payload[: len(payload) // 2]
        elif kind == "truncated_sexp":
            cut = payload[: int(len(payload) * 0.6)]
            rec.payload = cut
            data = _HEADER.pack(len(cut)) + cut
        elif kind == "unknown_predicate":
            i = payload.index(b"(GYR")
            payload = payload[:i] + _UNKNOWN + payload[i:]
            rec.payload = payload
            data = _HEADER.pack(len(payload)) + payload
        elif kind == "garbage":
            junk = bytes(self._rng.randrange(256) for _ in range(300)) + b"(()"
            rec.payload, rec.time = junk, math.nan
            data = _HEADER.pack(len(junk)) + junk
        elif kind == "oversize":
            data = _HEADER.pack(0x7FFFFFFF) + payload[:100]
        elif kind in ("close", "stall"):
            data = b""
        elif kind == "slow_drip":
            data = _HEADER.pack(len(payload)) + payload
            with self._lock:
                self.sent.append(rec)
            for b in data:
                if self._stop.wait(0.05):
                    break
                conn.sendall(bytes([b]))
                self._pump(conn, 0.0)
            return "silent"
        else:  # pragma: no cover
            raise AssertionError(kind)
        with self._lock:
            if kind not in ("close", "stall"):
                self.sent.append(rec)
        if data:
            conn.sendall(data)
        if kind in ("close", "truncated_frame"):
            conn.shutdown(socket.SHUT_RDWR)
            conn.close()
            self._conn = None
            return "closed"
        return "silent" if kind in ("truncated_stall", "stall", "oversize") else "ok"

    def _receive(self, payload: bytes) -> None:
        try:
            text = payload.decode("ascii")
        except UnicodeDecodeError:
            self.errors.append(f"agent frame is not ASCII: {payload[:40]!r}")
            return
        frame = Frame(text, len(self.sent) - 1)
        pos = 0
        while pos < len(text):
            if text[pos].isspace():
                pos += 1
                continue
            m = _INIT.match(text, pos)
            if m:
                frame.commands.append(("init", (m.group(1), m.group(2))))
                pos = m.end()
                continue
            m = _FLAT.match(text, pos)
            if not m:
                self.errors.append(f"unreadable agent command at {pos}: {text[pos:pos + 40]!r}")
                break
            frame.commands.append((m.group(1), tuple(m.group(2).split())))
            pos = m.end()
        with self._lock:
            self.frames.append(frame)
        for head, args in frame.commands:
            self._check(head, args)
            if head == "syn":
                self.syns += 1
                self.last_syn_msg = frame.after_msg
            elif head == "scene":
                self.scene = args[0] if args else ""
            else:
                self._queue.append((head, args))

    def _check(self, head: str, args: tuple[str, ...]) -> None:
        if head == "scene":
            if self.scene is not None:
                self.errors.append("second scene")
            if not (len(args) == 2 and args[0] in ("rsg/agent/nao/nao_hetero.rsg",) and args[1] == str(self.robot_type)):
                self.errors.append(f"scene {args!r} does not ask for rsg/agent/nao/nao_hetero.rsg {self.robot_type}")
        elif self.scene is None:
            self.errors.append(f"({head} ...) before scene")
        elif head == "init":
            if self.init is not None:
                self.errors.append("second init")
        elif head == "beam":
            if self.init is None and not any(h == "init" for h, _ in self._queue):
                self.errors.append("beam before init")
            if len(args) != 3 or not all(_NUM.match(a) for a in args):
                self.errors.append(f"beam needs 3 numbers, got {args!r}")
        elif head == "syn":
            if args:
                self.errors.append(f"syn takes no arguments, got {args!r}")
        elif head in self.eff_to_joint:
            if len(args) != 1 or not _NUM.match(args[0]):
                self.errors.append(f"({head} ...) needs one plain decimal, got {args!r}")
            elif not math.isfinite(float(args[0])):
                self.errors.append(f"({head} ...) is not finite")
        elif head in ("say", "pass"):
            pass
        else:
            self.errors.append(f"unknown effector {head!r}")

    def _realize(self) -> None:
        for head, args in self._queue:
            if head == "init":
                self.init = (int(args[0]), args[1])
                self._gs_unum_pending = True
            elif head == "beam":
                try:
                    self.beam = tuple(float(a) for a in args)  # type: ignore[assignment]
                except ValueError:
                    pass
            elif head in self.eff_to_joint:
                try:
                    v = float(args[0])
                except (ValueError, IndexError):
                    continue
                j = self.eff_to_joint[head]
                lo, hi = self.limits[j]
                if lo < self.q[j] < hi:       # the server ignores commands at or beyond a stop
                    self.v[j] = min(max(v, -VMAX), VMAX)
        self._queue.clear()

    def _step(self) -> None:
        self.sim_time = round(self.sim_time + DT, 6)
        for j in self.q:
            lo, hi = self.limits[j]
            self.q[j] = min(max(self.q[j] + self.v[j] * DT, lo), hi)

    def _perception(self, idx: int) -> str:
        def hj(name: str) -> str:
            deg = math.degrees(self.q[name])
            return f"(HJ (n {name}) (ax {deg:.2f}))"
        standing = self.beam is not None
        gs = "(GS (sl 0) (sr 0) (t 0.00) (pm BeforeKickOff))"
        if self._gs_unum_pending and self.init is not None:
            unum = self.init[0] or 1
            gs = f"(GS (unum {unum}) (team left) (sl 0) (sr 0) (t 0.00) (pm BeforeKickOff))"
            self._gs_unum_pending = False
        acc = "(ACC (n torso) (a 0.00 0.00 9.81))" if standing else "(ACC (n torso) (a 0.00 0.00 0.00))"
        parts = [f"(time (now {self.sim_time:.2f}))", gs, "(GYR (n torso) (rt 0.00 0.00 0.00))", acc,
                 hj("hj1"), hj("hj2")]
        if idx % 3 == 0:
            parts.append(self._see)
        parts += [hj(p) for p, _, _, _ in _ARMS]
        for side, leg in (("r", _RLEG), ("l", _LLEG)):
            for p, _, _, _ in leg[:5]:
                parts.append(hj(p))
            if standing:
                parts.append(self._frp[f"{side}f"])
            parts.append(hj(leg[5][0]))
            if self.robot_type == 4:
                if standing:
                    parts.append(self._frp[f"{side}f1"])
                parts.append(hj(_TOES[side][0]))
        return "".join(parts)
