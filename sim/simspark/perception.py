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
