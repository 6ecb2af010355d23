"""Soft start of a walk from standing: the teacher player brings the robot from its standing
posture into the gait, then hands over to the stored CPG at the one instant where the two agree.

Why: cpgwalk-fw --load free-runs at full amplitude from its first tick, i.e. from a mid-stride
posture. A robot standing still does not survive that for most teachers: measured open loop with
teachers/walk6.csv, settling in the gait's posture at 16 phases x 5 start conditions, 9 of the 16
phases fall while settling or within the first second, and the best phase still fell in 2 of 5.
The teacher search evaluated its gaits blended in from standing (teachers.walk_eval, smoothstep
over `ramp_s`), which is also how a robot starts walking.

On the bus (the controller's own commands, nothing else changes):

  tick 1                 CTRL_CMD learn: the controller passes the teacher through to the servos
  ticks 1 .. h-1         CTRL_TEACH: q(t) = (1 - a) q_stand + a q_teacher(t + c),  a = smoothstep(t / ramp_s)
  tick h                 CTRL_CMD load 0, CTRL_CMD free_run, no teacher: the stored CPG from here on

c is chosen so that the teacher's instant at tick h is the instant the stored parameters continue
from (`t_store`, the phase the demo stored them at): the CPG's first output is then the teacher's
next sample (to the readout's error, < 0.1 % of the amplitude), no jump. From tick h on the
teacher is off for good.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import can
import numpy as np

from sim.base.robot import TICK_S
from sim.bus.protocol import CMD_FREE_RUN, CMD_LEARN, CMD_LOAD, Protocol


def _smoothstep(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


class SoftStart:
    """RunConfig.extra for a walk: the ramped teacher, then load + free_run at tick `handover_tick`."""

    def __init__(self, proto: Protocol, teacher: Any, joints: Sequence[str], stand: dict[str, float],
                 t_store: float, ramp_s: float = 1.0, slot: int = 0, tick_s: float = TICK_S) -> None:
        from teachers.playback import LoopedTeacher
        if ramp_s <= 0:
            raise ValueError(f"soft start: ramp_s must be > 0, got {ramp_s}")
        self.proto, self.joints, self.slot, self.tick_s = proto, tuple(joints), slot, tick_s
        self.loop = LoopedTeacher(teacher)
        self.period = float(teacher.period)
        self.stand = np.array([float(stand.get(j, 0.0)) for j in self.joints])
        self.ramp_s = ramp_s
        # the handover: the first tick after the ramp plus half a period of the full gait
        self.handover_tick = int(math.ceil((ramp_s + 0.5 * self.period) / tick_s)) + 1
        t_h = (self.handover_tick - 1) * tick_s
        self.offset = (t_store - t_h) % self.period
        self.t_handover = t_h

    def sample(self, t: float) -> dict[str, float]:
        a = _smoothstep(t / self.ramp_s)
        q = self.loop.at(np.array([t + self.offset]))[0]
        return {j: float(v) for j, v in zip(self.joints, (1.0 - a) * self.stand + a * q)}

    def __call__(self, k: int, echo: int, t: float) -> list[can.Message]:
        def cmd(c: int, arg: int = 0) -> can.Message:
            return self.proto.encode("CTRL_CMD", {"command": c, "arg": arg, "counter": echo})
        if k == 1:
            return [cmd(CMD_LEARN), *self.proto.teach_frames(echo, self.sample(t))]
        if k < self.handover_tick:
            return self.proto.teach_frames(echo, self.sample(t))
        if k == self.handover_tick:
            return [cmd(CMD_LOAD, self.slot), cmd(CMD_FREE_RUN)]
        return []
