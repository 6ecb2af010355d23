"""The server NAO's joints: perceptor/effector names, axes, anchors and limits (type 0).

A view of sim.base.robot (the one joint table, read from sim/reference/nao_model.json; see
sim/reference/PROVENANCE.md). Frame: x = robot's right, y = forward, z = up, origin at the torso
centre, rest pose = all angles 0. Our ODE simulator (sim/) uses the very same frame, names and
signs, so no joint needs a sign flip or offset between the two (see README.md in this folder).

Order: the order in which the server's perception lists the HJ predicates (scene-tree order).
"""
from __future__ import annotations

from sim.base import robot
from sim.base.robot import TYPE4_TOE_JOINTS, Joint

__all__ = ["Joint", "JOINTS", "JOINT_NAMES", "BY_PERCEPTOR", "BY_EFFECTOR", "MAX_SPEED_RAD_S",
           "perceptor_to_effector", "effector_to_perceptor", "TYPE4_TOE_JOINTS"]

# The bridge's servo model takes one velocity clamp: the slowest joint's (the ankles', 6.1395 rad/s).
MAX_SPEED_RAD_S = robot.SLOWEST_MAX_SPEED_RAD_S

JOINTS: tuple[Joint, ...] = robot.JOINTS
JOINT_NAMES: tuple[str, ...] = robot.JOINT_NAMES
BY_PERCEPTOR: dict[str, Joint] = robot.BY_NAME
BY_EFFECTOR: dict[str, Joint] = robot.BY_EFFECTOR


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
