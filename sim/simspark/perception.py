"""Decode one server perception message into SI units.

Units in, per sim/reference/nao_model.json ("sensors") and the messages recorded from the server
(tests/simspark/recordings/): HJ degrees, GYR deg/s (torso frame), ACC m/s^2 (torso frame, reads
+9.81 in z standing: it is (a - g)), FRP contact point c in m (foot frame, relative to the foot
centre) and force f in N (foot frame), time in s. Units out: rad, rad/s, m/s^2, m, N, s.

Decoded: time, GS, GYR, ACC, HJ, FRP. Everything else (See, hear, AgentState, any unknown name)
is skipped and counted in Perception.skipped; names outside the known set are also counted in
Perception.unknown. A malformed known predicate raises PerceptionError (a ParseError) naming the
predicate and its offset.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

from .sexp import Node, ParseError, parse

__all__ = ["PerceptionError", "GameState", "FootContact", "Perception", "decode", "decode_message",
           "IGNORED_PREDICATES"]

DEG = math.pi / 180.0

# Predicates the server sends that the bridge does not use (vision, hearing, robot state).
IGNORED_PREDICATES = frozenset({"See", "hear", "AgentState", "TCH"})

# Strict decimal: no '_', nan, inf or hex, which Python's float() would accept.
_NUMBER = re.compile(r"[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][-+]?[0-9]+)?\Z")


class PerceptionError(ParseError):
    """A well-formed S-expression that is not a valid perception."""


@dataclass
class GameState:
    play_mode: str | None = None
    game_time: float | None = None     # s
    score_left: int | None = None
    score_right: int | None = None
    unum: int | None = None            # only in the first GS after init
    team: str | None = None            # "left" / "right", idem


@dataclass
class FootContact:
    point: tuple[float, float, float]  # m, foot frame, relative to the foot centre (sole at z = -0.01)
    force: tuple[float, float, float]  # N, foot frame


@dataclass
class Perception:
    time: float                                         # s, simulation time (time (now T))
    joints: dict[str, float] = field(default_factory=dict)   # rad, by perceptor name
    gyro: tuple[float, float, float] | None = None      # rad/s, torso frame
    acc: tuple[float, float, float] | None = None       # m/s^2, torso frame, +9.81 z standing
    feet: dict[str, FootContact] = field(default_factory=dict)  # only the feet with contact
    game: GameState | None = None
    skipped: dict[str, int] = field(default_factory=dict)    # name -> count (See, hear, unknown...)
    unknown: int = 0                                    # skipped names outside the known set

    def contact_force(self, foot: str) -> tuple[float, float, float]:
        """Force on foot `foot` (rf, lf, rf1, lf1), zero when the server sent no FRP (no contact)."""
        c = self.feet.get(foot)
        return c.force if c is not None else (0.0, 0.0, 0.0)


def _num(node: Node, item: object, what: str) -> float:
    if not isinstance(item, str) or _NUMBER.match(item) is None:
        raise PerceptionError(f"{node.head}: {what} is not a number ({_show(item)})", node.offset)
    v = float(item)
    if not math.isfinite(v):
        raise PerceptionError(f"{node.head}: {what} is out of range ({item})", node.offset)
    return v


def _int(node: Node, item: object, what: str) -> int:
    v = _num(node, item, what)
    if v != int(v):
        raise PerceptionError(f"{node.head}: {what} is not an integer ({item})", node.offset)
    return int(v)


def _show(item: object) -> str:
    if isinstance(item, str):
        return item if len(item) <= 20 else item[:20] + "..."
    return "a list"


def _fields(node: Node, allowed: set[str] | None = None) -> dict[str, Node]:
    """The (key value...) sub-lists of a predicate, by key; duplicates and stray atoms are errors."""
    out: dict[str, Node] = {}
    for item in node[1:]:
        if not isinstance(item, Node) or item.head is None:
            raise PerceptionError(f"{node.head}: expected (key value ...), got {_show(item)}", node.offset)
        key = item.head
        if allowed is not None and key not in allowed:
            continue  # forward compatible: a new field in a known predicate is ignored
        if key in out:
            raise PerceptionError(f"{node.head}: duplicate field {key!r}", item.offset)
        out[key] = item
    return out


def _need(node: Node, fields: dict[str, Node], key: str, n: int) -> Node:
    f = fields.get(key)
    if f is None:
        raise PerceptionError(f"{node.head}: missing ({key} ...)", node.offset)
    if len(f) != n + 1:
        raise PerceptionError(f"{node.head}: ({key} ...) needs {n} value(s), has {len(f) - 1}", f.offset)
    return f


def _vec3(node: Node, f: Node, scale: float = 1.0) -> tuple[float, float, float]:
    return (_num(node, f[1], f[0]) * scale, _num(node, f[2], f[0]) * scale, _num(node, f[3], f[0]) * scale)


def _name(node: Node, fields: dict[str, Node]) -> str:
    f = _need(node, fields, "n", 1)
    if not isinstance(f[1], str):
        raise PerceptionError(f"{node.head}: (n ...) is not a name", f.offset)
    return f[1]


def decode(exprs: list[Node]) -> Perception:
    """Turn the parsed top-level lists of one message into a Perception (SI units)."""
    time: float | None = None
    p = Perception(time=math.nan)
    for node in exprs:
        head = node.head
        if head is None:
            raise PerceptionError("top-level list without a predicate name", node.offset)
        if head == "time":
            if time is not None:
                raise PerceptionError("duplicate time", node.offset)
            f = _need(node, _fields(node, {"now"}), "now", 1)
            time = _num(node, f[1], "now")
        elif head == "HJ":
            fields = _fields(node, {"n", "ax"})
            name = _name(node, fields)
            ax = _need(node, fields, "ax", 1)
            if name in p.joints:
                raise PerceptionError(f"HJ: duplicate joint {name!r}", node.offset)
            p.joints[name] = _num(node, ax[1], "ax") * DEG
        elif head == "GYR":
            fields = _fields(node, {"n", "rt"})
            if p.gyro is not None:
                raise PerceptionError("duplicate GYR", node.offset)
            p.gyro = _vec3(node, _need(node, fields, "rt", 3), DEG)
        elif head == "ACC":
            fields = _fields(node, {"n", "a"})
            if p.acc is not None:
                raise PerceptionError("duplicate ACC", node.offset)
            p.acc = _vec3(node, _need(node, fields, "a", 3))
        elif head == "FRP":
            fields = _fields(node, {"n", "c", "f"})
            name = _name(node, fields)
            if name in p.feet:
                raise PerceptionError(f"FRP: duplicate foot {name!r}", node.offset)
            p.feet[name] = FootContact(_vec3(node, _need(node, fields, "c", 3)),
                                       _vec3(node, _need(node, fields, "f", 3)))
        elif head == "GS":
            p.game = _decode_gs(node)
        else:
            p.skipped[head] = p.skipped.get(head, 0) + 1
            if head not in IGNORED_PREDICATES:
                p.unknown += 1
    if time is None:
        raise PerceptionError("message has no (time (now T))", 0)
    p.time = time
    return p


def _decode_gs(node: Node) -> GameState:
    fields = _fields(node)
    g = GameState()
    if "pm" in fields:
        g.play_mode = _atom_value(node, fields["pm"])
    if "t" in fields:
        g.game_time = _num(node, _need(node, fields, "t", 1)[1], "t")
    if "sl" in fields:
        g.score_left = _int(node, _need(node, fields, "sl", 1)[1], "sl")
    if "sr" in fields:
        g.score_right = _int(node, _need(node, fields, "sr", 1)[1], "sr")
    if "unum" in fields:
        g.unum = _int(node, _need(node, fields, "unum", 1)[1], "unum")
    if "team" in fields:
        g.team = _atom_value(node, fields["team"])
    return g


def _atom_value(node: Node, f: Node) -> str:
    if len(f) != 2 or not isinstance(f[1], str):
        raise PerceptionError(f"{node.head}: ({f[0]} ...) needs one name", f.offset)
    return f[1]


def decode_message(payload: bytes) -> Perception:
    """parse + decode one framed payload."""
    return decode(parse(payload))


# ---------------------------------------------------------------------------------------------- fast path
# The server prints every perception in one fixed shape (time, GS, GYR, ACC, HJ, FRP with single
# spaces, fields in this order). decode_fast reads exactly that shape with one regex per top-level
# expression and skips the others (See, hear, ...) by counting brackets. It returns None, and the
# caller takes the strict path (parse + decode, which then names the problem), for anything else:
# another field order or spacing, a duplicate, a byte or atom the strict parser refuses, a number
# it would refuse, more than 16 KiB. So for every payload it returns either exactly what
# decode(parse(payload)) returns, or None (tested on recorded and mutated messages, test_fuzz.py).
_N = rb"([-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][-+]?[0-9]+)?)"
_A = rb"([!-'*-~]+)"
_TOP = re.compile(
    rb"\((?:"
    rb"HJ \(n " + _A + rb"\) \(ax " + _N + rb"\)\)"                                         # 1, 2
    rb"|time \(now " + _N + rb"\)\)"                                                          # 3
    rb"|FRP \(n " + _A + rb"\) \(c " + _N + b" " + _N + b" " + _N + rb"\) \(f " + _N + b" " + _N + b" " + _N + rb"\)\)"   # 4..10
    rb"|GYR \(n " + _A + rb"\) \(rt " + _N + b" " + _N + b" " + _N + rb"\)\)"                # 11..14
    rb"|ACC \(n " + _A + rb"\) \(a " + _N + b" " + _N + b" " + _N + rb"\)\)"                 # 15..18
    rb"|GS((?: \([!-'*-~]+ [!-'*-~]+\))*)\)"                                                 # 19
    rb"|" + _A + rb"[ ()]"                                                                   # 20: another predicate
    rb")")
_GS_ITEM = re.compile(rb" \(([!-'*-~]+) ([!-'*-~]+)\)")
_BAD_BYTE = re.compile(rb"[^ -~\t\r\n]")
_LONG_ATOM = re.compile(rb"[!-'*-~]{%d}" % (256 + 1))
_BRACKET = re.compile(rb"[()]")
_WS = b" \t\r\n"
_KNOWN = frozenset({"time", "HJ", "GYR", "ACC", "FRP", "GS"})
_FAST_MAX = 16 * 1024
_GS_NUM = re.compile(r"[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][-+]?[0-9]+)?\Z")


_NAME_CACHE: dict[bytes, str] = {}


def _name_of(b: bytes) -> str:
    s = _NAME_CACHE.get(b)
    if s is None:
        s = b.decode()
        if len(_NAME_CACHE) < 256:
            _NAME_CACHE[b] = s
    return s


def decode_fast(buf: bytes) -> Perception | None:
    """The perception in the server's own shape, or None (then use decode(parse(buf)))."""
    n = len(buf)
    if n > _FAST_MAX or _BAD_BYTE.search(buf) is not None or _LONG_ATOM.search(buf) is not None:
        return None
    p = Perception(time=math.nan)
    t: float | None = None
    gyro = acc = None
    joints, feet, skipped = p.joints, p.feet, p.skipped
    check = 0.0          # the sum of every number read: not finite iff one of them overflowed (1e999)
    pos = 0
    match = _TOP.match
    while True:
        while pos < n and buf[pos] in _WS:
            pos += 1
        if pos >= n:
            break
        m = match(buf, pos)
        if m is None:
            return None
        k = m.lastindex
        if k == 2:
            name = _name_of(m[1])
            if name in joints:
                return None
            v = float(m[2])
            check += v
            joints[name] = v * DEG
        elif k == 10:
            name = _name_of(m[4])
            if name in feet:
                return None
            c = (float(m[5]), float(m[6]), float(m[7]))
            f = (float(m[8]), float(m[9]), float(m[10]))
            check += c[0] + c[1] + c[2] + f[0] + f[1] + f[2]
            feet[name] = FootContact(c, f)
        elif k == 3:
            if t is not None:
                return None
            t = float(m[3])
            check += t
        elif k == 14:
            if gyro is not None:
                return None
            g = (float(m[12]), float(m[13]), float(m[14]))
            check += g[0] + g[1] + g[2]
            gyro = (g[0] * DEG, g[1] * DEG, g[2] * DEG)
        elif k == 18:
            if acc is not None:
                return None
            a = (float(m[16]) * 1.0, float(m[17]) * 1.0, float(m[18]) * 1.0)
            check += a[0] + a[1] + a[2]
            acc = a
        elif k == 19:
            gs = _gs_fast(m[19])
            if gs is None:
                return None
            p.game = gs
        elif k == 20:
            head = _name_of(m[20])
            if head in _KNOWN:
                return None            # a known predicate in another shape: the strict path decides
            end = _skip(buf, pos)
            if end < 0:
                return None
            skipped[head] = skipped.get(head, 0) + 1
            if head not in IGNORED_PREDICATES:
                p.unknown += 1
            pos = end
            continue
        else:
            return None
        pos = m.end()
    if t is None or not math.isfinite(check):
        return None
    p.time, p.gyro, p.acc = t, gyro, acc
    return p


def _skip(buf: bytes, pos: int) -> int:
    """End of the bracketed expression starting at buf[pos] == '(', or -1 (unbalanced, too deep)."""
    depth = 0
    for m in _BRACKET.finditer(buf, pos):
        if buf[m.start()] == 0x28:
            depth += 1
            if depth > 16:
                return -1
        else:
            depth -= 1
            if depth == 0:
                return m.end()
    return -1


def _gs_fast(body: bytes) -> GameState | None:
    g = GameState()
    seen = set()
    for m in _GS_ITEM.finditer(body):
        key, val = m.group(1).decode(), m.group(2).decode()
        if key in seen:
            return None
        seen.add(key)
        if key == "pm":
            g.play_mode = val
        elif key == "team":
            g.team = val
        elif key in ("t", "sl", "sr", "unum"):
            if _GS_NUM.match(val) is None:
                return None
            v = float(val)
            if not math.isfinite(v):
                return None
            if key == "t":
                g.game_time = v
            else:
                if v != int(v):
                    return None
                if key == "sl":
                    g.score_left = int(v)
                elif key == "sr":
                    g.score_right = int(v)
                else:
                    g.unum = int(v)
    return g
