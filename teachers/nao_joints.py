"""The SimSpark (rcssserver3d 0.7.3) type-0 NAO's 22 hinge joints: perceptor names and limits.

Facts transcribed from the project's reference data (sim/reference/nao_model.json, itself read
from SimSpark's rsg files: naoneckhead.rsg, naoarm.rsg, naoleg.rsg). Names are the perceptor names
(`rlj3`, ...), which is how agents, teacher files and the CAN protocol name joints. SimSpark signs
differ from the Aldebaran ones: pitch axes are +x (the robot's right), so lj3 > 0 swings the leg
forward, lj4 < 0 bends the knee, lj5 > 0 lifts the toes.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class JointSpec:
    name: str
    lower_rad: float
    upper_rad: float
    what: str


# (perceptor name, lower deg, upper deg, what it is); the order is SimSpark's joint order.
_TABLE: tuple[tuple[str, float, float, str], ...] = (
    ("hj1", -120, 120, "head yaw"),
    ("hj2", -45, 45, "head pitch (+ = look up)"),
    ("raj1", -120, 120, "right shoulder pitch (+ = raise arm)"),
    ("raj2", -95, 1, "right shoulder roll"),
    ("raj3", -120, 120, "right elbow yaw"),
    ("raj4", -1, 90, "right elbow roll"),
    ("laj1", -120, 120, "left shoulder pitch (+ = raise arm)"),
    ("laj2", -1, 95, "left shoulder roll"),
    ("laj3", -120, 120, "left elbow yaw"),
    ("laj4", -90, 1, "left elbow roll"),
    ("rlj1", -90, 1, "right hip yaw-pitch"),
    ("rlj2", -45, 25, "right hip roll"),
    ("rlj3", -25, 100, "right hip pitch (+ = leg forward)"),
    ("rlj4", -130, 1, "right knee pitch (- = bend)"),
    ("rlj5", -45, 75, "right ankle pitch (+ = toes up)"),
    ("rlj6", -25, 45, "right ankle roll"),
    ("llj1", -90, 1, "left hip yaw-pitch"),
    ("llj2", -25, 45, "left hip roll"),
    ("llj3", -25, 100, "left hip pitch (+ = leg forward)"),
    ("llj4", -130, 1, "left knee pitch (- = bend)"),
    ("llj5", -45, 75, "left ankle pitch (+ = toes up)"),
    ("llj6", -45, 25, "left ankle roll"),
)

JOINTS: dict[str, JointSpec] = {
    name: JointSpec(name, math.radians(lo), math.radians(hi), what) for name, lo, hi, what in _TABLE
}
JOINT_NAMES: tuple[str, ...] = tuple(JOINTS)

# Every joint's motor speed limit in SimSpark (hingejoint.rsg: 351.77 deg/s).
MAX_SPEED_RAD_S = math.radians(351.77)
