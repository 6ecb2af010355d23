"""Our ODE simulator as a NaoDevice: the same SensorFrame as SimSparkDevice, plus the ground truth.

The bus nodes drive either this or SimSparkDevice through the same four calls. With
`server_precision=True` (default) the readings are rounded the way the server prints them (angles
0.01 deg, gyro 0.01 deg/s, acc 0.01 m/s^2, foot forces 0.01 N, contact points 0.01 m) so that the
pose estimate sees data of the same quality on both; `truth` carries what only our simulator knows.
(This adapter could move to sim/ proper once the bus nodes exist; it only uses sim.world's public API.)
"""
from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from sim.world import BEAM_Z, World, heading_of, quat_to_rot

from .device import CONTACT_N, FEET, SensorFrame
from .joints import JOINT_NAMES
from .pose import PoseEstimator

__all__ = ["OdeDevice"]


def _r2(v: float) -> float:
    return round(float(v), 2)


class OdeDevice:
    joint_names = JOINT_NAMES

    def __init__(self, world: World | None = None, *, beam: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 settle_s: float = 0.5, server_precision: bool = True, z: float = BEAM_Z) -> None:
        self.world = world or World()
        if self.world.joint_names != JOINT_NAMES:
            raise ValueError("OdeDevice: the world's joints are not the type-0 NAO's 22 in SimSpark order")
        self.beam, self.settle_s, self.server_precision, self.z = beam, settle_s, server_precision, z
        self.pose = PoseEstimator()
        self._seq = 0
        self._started = False

    def start(self) -> SensorFrame:
        x, y, heading = self.beam
        self.pose.reset()
        self._seq = 0
        s = self.world.reset(x=x, y=y, heading_deg=heading, z=self.z, settle_s=self.settle_s)
        self._started = True
        return self._frame(s)

    def set_targets(self, targets: Mapping[str, float]) -> None:
        self.world.set_targets(dict(targets))

    def step(self) -> SensorFrame:
        if not self._started:
            raise RuntimeError("OdeDevice: step() before start()")
        self.world.step(1)
        return self._frame(self.world.sensors())

    def close(self) -> None:
        self._started = False

    def _frame(self, s) -> SensorFrame:  # noqa: ANN001 - sim.world.Sensors
        p = self.server_precision
        q = {n: (math.radians(_r2(math.degrees(v))) if p else float(v)) for n, v in zip(JOINT_NAMES, s.q)}
        gyro = tuple(math.radians(_r2(math.degrees(v))) if p else float(v) for v in s.gyro)
        acc = tuple(_r2(v) if p else float(v) for v in s.acc)
        force, point = {}, {}
        for i, f in enumerate(FEET):   # sim: row 0 = right, row 1 = left
            fv = tuple(_r2(v) if p else float(v) for v in s.foot_force[i])
            has = int(s.foot_contacts[i]) > 0
            force[f] = fv if has else (0.0, 0.0, 0.0)
            point[f] = tuple(_r2(v) if p else float(v) for v in s.foot_cop[i]) if has else None
        self._seq += 1
        frame = SensorFrame(seq=self._seq, time=float(s.time), positions=q,
                            velocities={n: float(v) for n, v in zip(JOINT_NAMES, s.dq)},
                            gyro=gyro, acc=acc, foot_force=force, foot_point=point,
                            contact={f: force[f][2] > CONTACT_N for f in FEET})
        frame.pose = self.pose.update(frame.time, q, gyro, acc, force)
        r = quat_to_rot(s.torso_quat)
        frame.truth = {"position": np.asarray(s.torso_pos, dtype=float).copy(), "rotation": r,
                       "heading_deg": heading_of(s.torso_quat), "fallen": bool(s.fallen)}
        return frame
