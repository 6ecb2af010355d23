"""The server NAO's joints: perceptor/effector names, axes, anchors and limits (type 0).

Numbers from sim/reference/nao_model.json ("joints"; transcribed from the rcssserver3d 0.7.3
rsg files, see sim/reference/PROVENANCE.md). Frame: x = robot's right, y = forward, z = up, origin at the torso centre, rest pose =
all angles 0. Our ODE simulator (sim/) uses the very same frame, names and signs, so no joint needs a
sign flip or offset between the two (see README.md in this folder).

Order: the order in which the server's perception lists the HJ predicates (scene-tree order).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Joint", "JOINTS", "JOINT_NAMES", "BY_PERCEPTOR", "BY_EFFECTOR", "MAX_SPEED_RAD_S",
           "perceptor_to_effector", "effector_to_perceptor", "TYPE4_TOE_JOINTS"]

# Hinge motor velocity clamp, identical for all joints of type 0 (3.14159265 * 351.77 / 180).
MAX_SPEED_RAD_S = 6.1395


@dataclass(frozen=True)
class Joint:
    perceptor: str                      # name in (HJ (n NAME) (ax DEG))
    effector: str                       # name of the velocity command (NAME VEL)
    parent: str
    child: str
    anchor: tuple[float, float, float]  # m, torso frame at rest
    axis: tuple[float, float, float]    # unit vector, torso frame at rest
    lower_deg: float
    upper_deg: float

    @property
    def lower(self) -> float:
        return math.radians(self.lower_deg)

    @property
    def upper(self) -> float:
        return math.radians(self.upper_deg)


_S = 0.7071  # the hip yaw-pitch axes as printed in the rsg (not renormalised there either)

JOINTS: tuple[Joint, ...] = (
    Joint("hj1", "he1", "torso", "neck", (0.0, 0.0, 0.09), (0, 0, 1), -120, 120),
    Joint("hj2", "he2", "neck", "head", (0.0, 0.0, 0.15), (1, 0, 0), -45, 45),
    Joint("raj1", "rae1", "torso", "rshoulder", (0.098, 0.0, 0.075), (1, 0, 0), -120, 120),
    Joint("raj2", "rae2", "rshoulder", "rupperarm", (0.098, 0.0, 0.075), (0, 0, 1), -95, 1),
    Joint("raj3", "rae3", "rupperarm", "relbow", (0.098, 0.09, 0.084), (0, 1, 0), -120, 120),
    Joint("raj4", "rae4", "relbow", "rlowerarm", (0.098, 0.09, 0.084), (0, 0, 1), -1, 90),
    Joint("laj1", "lae1", "torso", "lshoulder", (-0.098, 0.0, 0.075), (1, 0, 0), -120, 120),
    Joint("laj2", "lae2", "lshoulder", "lupperarm", (-0.098, 0.0, 0.075), (0, 0, 1), -1, 95),
    Joint("laj3", "lae3", "lupperarm", "lelbow", (-0.098, 0.09, 0.084), (0, 1, 0), -120, 120),
    Joint("laj4", "lae4", "lelbow", "llowerarm", (-0.098, 0.09, 0.084), (0, 0, 1), -90, 1),
    Joint("rlj1", "rle1", "torso", "rhip1", (0.055, -0.01, -0.115), (-_S, 0, _S), -90, 1),
    Joint("rlj2", "rle2", "rhip1", "rhip2", (0.055, -0.01, -0.115), (0, 1, 0), -45, 25),
    Joint("rlj3", "rle3", "rhip2", "rthigh", (0.055, -0.01, -0.115), (1, 0, 0), -25, 100),
    Joint("rlj4", "rle4", "rthigh", "rshank", (0.055, -0.005, -0.235), (1, 0, 0), -130, 1),
    Joint("rlj5", "rle5", "rshank", "rankle", (0.055, -0.005, -0.335), (1, 0, 0), -45, 75),
    Joint("rlj6", "rle6", "rankle", "rfoot", (0.055, -0.005, -0.34), (0, 1, 0), -25, 45),
    Joint("llj1", "lle1", "torso", "lhip1", (-0.055, -0.01, -0.115), (-_S, 0, -_S), -90, 1),
    Joint("llj2", "lle2", "lhip1", "lhip2", (-0.055, -0.01, -0.115), (0, 1, 0), -25, 45),
    Joint("llj3", "lle3", "lhip2", "lthigh", (-0.055, -0.01, -0.115), (1, 0, 0), -25, 100),
    Joint("llj4", "lle4", "lthigh", "lshank", (-0.055, -0.005, -0.235), (1, 0, 0), -130, 1),
    Joint("llj5", "lle5", "lshank", "lankle", (-0.055, -0.005, -0.335), (1, 0, 0), -45, 75),
    Joint("llj6", "lle6", "lankle", "lfoot", (-0.055, -0.005, -0.34), (0, 1, 0), -45, 25),
)

JOINT_NAMES: tuple[str, ...] = tuple(j.perceptor for j in JOINTS)
BY_PERCEPTOR: dict[str, Joint] = {j.perceptor: j for j in JOINTS}
BY_EFFECTOR: dict[str, Joint] = {j.effector: j for j in JOINTS}

# Robot type 4 adds toe hinges (limits -1..70 deg); we know their names so that a type-4 message
# decodes, but the bridge drives type 0.
TYPE4_TOE_JOINTS: dict[str, str] = {"rlj7": "rle7", "llj7": "lle7"}


def perceptor_to_effector(name: str) -> str:
    """hj1 -> he1, rlj3 -> rle3, laj2 -> lae2 (the 'j' of the perceptor becomes 'e')."""
    if name in BY_PERCEPTOR:
        return BY_PERCEPTOR[name].effector
    if name in TYPE4_TOE_JOINTS:
        return TYPE4_TOE_JOINTS[name]
    raise KeyError(f"unknown joint perceptor {name!r}")


def effector_to_perceptor(name: str) -> str:
    if name in BY_EFFECTOR:
        return BY_EFFECTOR[name].perceptor
    for p, e in TYPE4_TOE_JOINTS.items():
        if e == name:
            return p
    raise KeyError(f"unknown joint effector {name!r}")
