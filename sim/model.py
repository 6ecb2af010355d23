"""Loads and validates a robot model file (sim/nao_type0.json, written by sim/make_model.py).

Every problem is reported as one ModelError line naming the file and the field, e.g.
`sim/nao_type0.json: joints[3].axis: expected 3 finite numbers, got [0, 0]`.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

DEFAULT_MODEL = Path(__file__).resolve().parent / "nao_type0.json"
FORMAT = "cpgwalk-nao-model/1"
SHAPES = ("box", "sphere", "capsule")


class ModelError(ValueError):
    """A malformed or inconsistent model file; str() is one line naming file and field."""


@dataclass(frozen=True)
class Body:
    name: str
    mass: float                      # kg
    shape: str                       # box | sphere | capsule
    lengths: tuple[float, float, float] | None  # box edge lengths (m), body frame x y z
    radius: float | None             # sphere / capsule radius (m)
    length: float | None             # capsule cylinder length without the caps (m), along z
    rest_pos: tuple[float, float, float]  # m, model frame, rest pose
    collider: bool


@dataclass(frozen=True)
class Joint:
    name: str                        # perceptor name (hj1 ...), the name used everywhere in sim/
    effector: str                    # SimSpark effector name (he1 ...)
    parent: str                      # ODE body2
    child: str                       # ODE body1
    anchor: tuple[float, float, float]  # m, model frame, rest pose
    axis: tuple[float, float, float]    # model frame, as given (ODE normalises)
    lower: float                     # rad
    upper: float                     # rad
    max_speed: float                 # rad/s, servo velocity clamp
    fmax: float                      # N·m, hinge motor dParamFMax


@dataclass(frozen=True)
class HingeParams:
    cfm: float
    stop_cfm: float
    stop_erp: float
    fudge_factor: float
    bounce: float


@dataclass(frozen=True)
class Model:
    path: Path
    robot_type: int
    bodies: tuple[Body, ...]
    joints: tuple[Joint, ...]        # in the canonical joint order
    hinge: HingeParams
    feet: tuple[str, str]            # (right, left) foot body names
    imu_body: str
    total_mass: float
    standing_height: float
    sole_z: float                    # sole height relative to the torso centre at rest (m)
    head_top_z: float
    torso_height: float              # torso-centre height when standing (m)
    provenance: dict[str, Any]

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def body_index(self, name: str) -> int:
        for i, b in enumerate(self.bodies):
            if b.name == name:
                return i
        raise KeyError(name)

    def joint_index(self, name: str) -> int:
        for i, j in enumerate(self.joints):
            if j.name == name:
                return i
        raise KeyError(f"unknown joint {name!r}; joints are {' '.join(self.joint_names)}")


class _Reader:
    """Typed field access that raises one-line ModelErrors with the field's path."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def fail(self, where: str, msg: str) -> ModelError:
        return ModelError(f"{self.path}: {where}: {msg}")

    def get(self, d: Any, key: str, where: str) -> Any:
        if not isinstance(d, dict):
            raise self.fail(where, "expected an object")
        if key not in d:
            raise self.fail(f"{where}.{key}" if where else key, "missing")
        return d[key]

    def num(self, d: Any, key: str, where: str, positive: bool = False) -> float:
        v = self.get(d, key, where)
        w = f"{where}.{key}" if where else key
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.fail(w, f"expected a finite number, got {v!r}")
        if positive and not v > 0:
            raise self.fail(w, f"must be > 0, got {v!r}")
        return float(v)

    def vec3(self, d: Any, key: str, where: str, positive: bool = False) -> tuple[float, float, float]:
        v = self.get(d, key, where)
        w = f"{where}.{key}"
        if (not isinstance(v, list) or len(v) != 3
                or any(isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) for x in v)):
            raise self.fail(w, f"expected 3 finite numbers, got {v!r}")
        if positive and not all(x > 0 for x in v):
            raise self.fail(w, f"all must be > 0, got {v!r}")
        return (float(v[0]), float(v[1]), float(v[2]))

    def text(self, d: Any, key: str, where: str) -> str:
        v = self.get(d, key, where)
        if not isinstance(v, str) or not v:
            raise self.fail(f"{where}.{key}" if where else key, f"expected a non-empty string, got {v!r}")
        return v


def _body(r: _Reader, b: Any, where: str) -> Body:
    name = r.text(b, "name", where)
    mass = r.num(b, "mass_kg", where, positive=True)
    sh = r.get(b, "shape", where)
    kind = r.text(sh, "kind", f"{where}.shape")
    lengths = radius = length = None
    if kind == "box":
        lengths = r.vec3(sh, "lengths_m", f"{where}.shape", positive=True)
    elif kind == "sphere":
        radius = r.num(sh, "radius_m", f"{where}.shape", positive=True)
    elif kind == "capsule":
        radius = r.num(sh, "radius_m", f"{where}.shape", positive=True)
        length = r.num(sh, "length_m", f"{where}.shape", positive=True)
        if r.get(sh, "axis", f"{where}.shape") != "z":
            raise r.fail(f"{where}.shape.axis", "only 'z' capsules are supported")
    else:
        raise r.fail(f"{where}.shape.kind", f"expected one of {', '.join(SHAPES)}, got {kind!r}")
    coll = r.get(b, "collider", where)
    if not isinstance(coll, bool):
        raise r.fail(f"{where}.collider", f"expected true or false, got {coll!r}")
    return Body(name, mass, kind, lengths, radius, length, r.vec3(b, "rest_pos_m", where), coll)


def _joint(r: _Reader, j: Any, where: str, bodies: dict[str, Body]) -> Joint:
    name = r.text(j, "name", where)
    parent = r.text(j, "parent", where)
    child = r.text(j, "child", where)
    for key, v in (("parent", parent), ("child", child)):
        if v not in bodies:
            raise r.fail(f"{where}.{key}", f"no body named {v!r}")
    if parent == child:
        raise r.fail(f"{where}.child", "child and parent are the same body")
    axis = r.vec3(j, "axis", where)
    if math.sqrt(sum(x * x for x in axis)) < 1e-6:
        raise r.fail(f"{where}.axis", f"zero-length axis {list(axis)!r}")
    lo = r.num(j, "lower_deg", where)
    hi = r.num(j, "upper_deg", where)
    if not lo < hi:
        raise r.fail(f"{where}.upper_deg", f"must exceed lower_deg ({lo!r}), got {hi!r}")
    if lo < -180 or hi > 180:
        raise r.fail(f"{where}.lower_deg", f"limits must lie within ±180°, got [{lo}, {hi}]")
    return Joint(name, r.text(j, "effector", where), parent, child, r.vec3(j, "anchor_m", where), axis,
                 math.radians(lo), math.radians(hi), r.num(j, "max_speed_rad_s", where, positive=True),
                 r.num(j, "fmax_Nm", where, positive=True))


def load_model(path: str | Path = DEFAULT_MODEL) -> Model:
    """Reads and validates a model file; raises ModelError (one line) on any problem."""
    path = Path(path)
    r = _Reader(path)
    try:
        raw = json.loads(path.read_text())
    except OSError as e:
        raise ModelError(f"{path}: cannot read: {e.strerror}") from None
    except json.JSONDecodeError as e:
        raise ModelError(f"{path}: line {e.lineno} column {e.colno}: invalid JSON: {e.msg}") from None
    if r.get(raw, "format", "") != FORMAT:
        raise r.fail("format", f"expected {FORMAT!r}, got {raw.get('format')!r}")
    rtype = r.get(raw, "robot_type", "")
    if not isinstance(rtype, int) or isinstance(rtype, bool):
        raise r.fail("robot_type", f"expected an integer, got {rtype!r}")

    braw = r.get(raw, "bodies", "")
    if not isinstance(braw, list) or not braw:
        raise r.fail("bodies", "expected a non-empty list")
    bodies: dict[str, Body] = {}
    for i, b in enumerate(braw):
        body = _body(r, b, f"bodies[{i}]")
        if body.name in bodies:
            raise r.fail(f"bodies[{i}].name", f"duplicate body {body.name!r}")
        bodies[body.name] = body

    order = r.get(raw, "joint_order", "")
    if not isinstance(order, list) or not all(isinstance(n, str) for n in order) or len(set(order)) != len(order):
        raise r.fail("joint_order", "expected a list of distinct joint names")
    jraw = r.get(raw, "joints", "")
    if not isinstance(jraw, list):
        raise r.fail("joints", "expected a list")
    joints = [_joint(r, j, f"joints[{i}]", bodies) for i, j in enumerate(jraw)]
    names = [j.name for j in joints]
    if names != order:
        raise r.fail("joints", f"names {' '.join(names)} are not in joint_order ({' '.join(order)})")
    # The joints must form a tree rooted at the first body: every other body is the child of
    # exactly one joint, and following parents from any body reaches the root without a cycle.
    root = braw[0]["name"]
    parent_of: dict[str, str] = {}
    for i, j in enumerate(joints):
        if j.child in parent_of:
            raise r.fail(f"joints[{i}].child", f"body {j.child!r} already has a parent joint")
        if j.child == root:
            raise r.fail(f"joints[{i}].child", f"the root body {root!r} cannot be a child")
        parent_of[j.child] = j.parent
    for name in bodies:
        seen, b = set(), name
        while b != root:
            if b not in parent_of:
                raise r.fail("joints", f"body {name!r} is not connected to the root {root!r}")
            if b in seen:
                raise r.fail("joints", f"joint cycle through body {b!r}")
            seen.add(b)
            b = parent_of[b]

    hp = r.get(raw, "hinge_params", "")
    hinge = HingeParams(*(r.num(hp, k, "hinge_params") for k in
                          ("cfm", "stop_cfm", "stop_erp", "fudge_factor", "bounce")))
    feet_raw = r.get(raw, "feet", "")
    feet = (r.text(feet_raw, "right", "feet"), r.text(feet_raw, "left", "feet"))
    for side, f in zip(("right", "left"), feet):
        if f not in bodies or not bodies[f].collider or bodies[f].shape != "box":
            raise r.fail(f"feet.{side}", f"{f!r} is not a body with a box collider")
    imu = r.text(raw, "imu_body", "")
    if imu not in bodies:
        raise r.fail("imu_body", f"no body named {imu!r}")

    t = r.get(raw, "totals", "")
    nb = r.get(t, "n_bodies", "totals")
    nj = r.get(t, "n_joints", "totals")
    if nb != len(bodies):
        raise r.fail("totals.n_bodies", f"says {nb!r} but the file has {len(bodies)} bodies")
    if nj != len(joints):
        raise r.fail("totals.n_joints", f"says {nj!r} but the file has {len(joints)} joints")
    total = r.num(t, "total_mass_kg", "totals", positive=True)
    msum = math.fsum(b.mass for b in bodies.values())
    if abs(msum - total) > 1e-9:
        raise r.fail("totals.total_mass_kg", f"says {total!r} but the body masses add up to {msum!r}")
    prov = r.get(raw, "provenance", "")
    if not isinstance(prov, dict):
        raise r.fail("provenance", "expected an object")
    return Model(path, rtype, tuple(bodies.values()), tuple(joints), hinge, feet, imu, total,
                 r.num(t, "standing_height_m", "totals", positive=True),
                 r.num(t, "sole_z_rel_torso_m", "totals"), r.num(t, "head_top_z_rel_torso_m", "totals"),
                 r.num(t, "torso_centre_height_m", "totals", positive=True), prov)
