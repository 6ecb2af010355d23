"""A test stand for the simulated robot: a gantry that holds the torso in the air while the
controller learns, so the open-loop teacher cannot walk the robot into a fall before the CPG has
locked (a real biped is taught on a stand or in a harness for the same reason).

    plant = Gantry(world, lift_m=0.08)     # wraps sim.world.World; the HIL's drives act on it
    RunConfig(..., plant_wrap=lambda w: Gantry(w))

Before every physics step it applies a spring-damper force at the torso centre towards a point
above the start position (sim.world.World.push for one step), plus the robot's weight:

    F = m g e_z + kp (p_hold - p) - kd v,    p_hold rises from the settled height by `lift_m`
                                              over `lift_s` (smoothstep), then stays

so the soles clear the ground (a straight leg is the longest a leg gets) and the legs swing
freely. Only a force is applied, at the torso centre: the body hangs like a pendulum below it
(the centre of mass is lower), which is stable; the legs' swing makes it sway a little. The
controller does not see any of this differently: it has no sensory input into the CPG, so the
learned parameters do not depend on where the robot is (hil/README.md, "demo").

Gains: kp dt^2 / m = 0.17 and kd dt / m = 0.43 at dt = 0.02 s, m = 4.6 kg: well inside the
explicit-force stability range of one 20 ms step (both < 1).
"""
from __future__ import annotations

from typing import Any

import numpy as np

G = 9.81


class Gantry:
    """A sim.bus.lockstep.Plant: the world, with the torso held by a spring-damper."""

    def __init__(self, world: Any, lift_m: float = 0.08, lift_s: float = 1.0, kp: float = 2000.0,
                 kd: float = 100.0) -> None:
        if not (0.0 <= lift_m <= 0.5 and lift_s > 0 and kp > 0 and kd >= 0):
            raise ValueError(f"gantry: lift_m in [0, 0.5] m, lift_s > 0, kp > 0, kd >= 0; got {lift_m}, {lift_s}, {kp}, {kd}")
        self.world = world
        self.mass = float(world.model.total_mass)   # 4.6071 kg
        p = np.asarray(world.sensors().torso_pos, dtype=float)
        self.p0 = p.copy()
        self.lift_m, self.lift_s, self.kp, self.kd = lift_m, lift_s, kp, kd
        self.t0 = float(world.time)
        self.max_force = 0.0

    def hold_point(self, t: float) -> np.ndarray:
        x = min(max((t - self.t0) / self.lift_s, 0.0), 1.0)
        return self.p0 + np.array([0.0, 0.0, self.lift_m * x * x * (3.0 - 2.0 * x)])

    # the Plant interface of sim.bus.lockstep
    def set_targets(self, targets: np.ndarray) -> None:
        self.world.set_targets(targets)

    def step(self, n: int = 1) -> int:
        done = 0
        for _ in range(n):
            s = self.world.sensors()
            f = (np.array([0.0, 0.0, self.mass * G]) + self.kp * (self.hold_point(self.world.time) - s.torso_pos)
                 - self.kd * np.asarray(s.torso_vel))
            self.max_force = max(self.max_force, float(np.linalg.norm(f)))
            self.world.push(f, self.world.options.dt)   # for exactly the next step
            done += self.world.step(1)
        return done

    def sensors(self) -> Any:
        return self.world.sensors()

    @property
    def time(self) -> float:
        return float(self.world.time)
