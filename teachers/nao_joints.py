"""The NAO's joints as teachers use them: name -> limits in rad (a view of sim.base.robot).

The facts live in sim/base/robot.py (read from sim/reference/nao_model.json); this module keeps
the teachers' names for them. Names are the perceptor names (`rlj3`, ...), which is how agents,
teacher files and the CAN protocol name joints.
"""
from __future__ import annotations

from dataclasses import dataclass

from sim.base import robot


@dataclass(frozen=True)
class JointSpec:
    name: str
    lower_rad: float
    upper_rad: float
    what: str


JOINTS: dict[str, JointSpec] = {j.name: JointSpec(j.name, j.lower, j.upper, j.what) for j in robot.JOINTS}
JOINT_NAMES: tuple[str, ...] = robot.JOINT_NAMES

# Every joint's motor speed limit in SimSpark (hingejoint.rsg: 351.77 deg/s).
MAX_SPEED_RAD_S = robot.HINGE_MAX_SPEED_RAD_S
