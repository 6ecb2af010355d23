"""Position servos on top of the server's velocity effectors.

The server's hinge effectors take a velocity (rad/s, written to ODE dParamVel, clamped to
6.1395 rad/s). Our simulator (sim/csrc/simcore.c) turns a position target into that velocity with a
P loop inside its physics step: v = clamp(kp * (target - q), +-vmax), kp = WorldOptions.servo_kp
(25 1/s, so kp*dt = 0.5 at 20 ms). The bridge uses the same law and the same gain (imported, so the
two cannot drift apart), with one difference forced by the protocol:

Latency. A command sent in reply to the message stamped T is realised at the start of the next
server cycle and first shows in the message stamped T + 0.04; meanwhile the previous command is
still moving the joint. A plain P loop on the received angle therefore sees two cycles of delay,
and with kp*dt = 0.5 the closed loop z^2 - z + kp*dt = 0 has complex poles |z| = 0.71 (it rings).
With `predict=True` (default) the servo first predicts the angle the joint will have when the new
command takes effect, q_hat = q + dt * v_previous (the previous command is what the joint moves at
during the step in between), and applies the P law to q_hat. When the motor reaches the commanded
velocity (FMax 10 N*m allows this for an unloaded joint) that reproduces our simulator's response
exactly, one 20 ms cycle later: the closed loop pole is again 1 - kp*dt = 0.5.

Limits. The server ignores a command while the joint is at or beyond a stop and keeps the old
velocity, so a joint driven into a stop can stay pinned. Targets are therefore clamped to the
range shrunk by `limit_margin` (0.5 deg) on each side.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping

from sim.base.robot import SIMSPARK_CYCLE_S
from sim.options import WorldOptions

from .joints import BY_PERCEPTOR, JOINT_NAMES, MAX_SPEED_RAD_S

__all__ = ["DEFAULT_KP", "CYCLE_S", "LIMIT_MARGIN_RAD", "VelocityServos"]

DEFAULT_KP: float = WorldOptions().servo_kp   # 1/s, the same default as our simulator's servos
CYCLE_S = SIMSPARK_CYCLE_S                    # server cycle (one dWorldStep of 20 ms)
LIMIT_MARGIN_RAD = math.radians(0.5)


class VelocityServos:
    """P loops for a set of joints: position targets in, effector velocities out (both by name)."""

    def __init__(self, joints: Iterable[str] = JOINT_NAMES, *, kp: float = DEFAULT_KP,
                 vmax: float = MAX_SPEED_RAD_S, dt: float = CYCLE_S, predict: bool = True,
                 limit_margin: float = LIMIT_MARGIN_RAD) -> None:
        self.joints = tuple(joints)
        for name in self.joints:
            if name not in BY_PERCEPTOR:
                raise KeyError(f"unknown joint {name!r}")
        for label, v in (("kp", kp), ("vmax", vmax), ("dt", dt)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"VelocityServos: {label} must be finite and > 0, got {v!r}")
        if kp * dt >= 1.0:
            # With prediction the pole is 1 - kp*dt; at >= 1 it is on or outside -1 for kp*dt >= 2
            # and oscillates for kp*dt > 1. Our simulator's default is 0.5.
            raise ValueError(f"VelocityServos: kp*dt = {kp * dt:.3g} >= 1 would overshoot every cycle")
        self.kp, self.vmax, self.dt, self.predict = kp, vmax, dt, predict
        self.limit_margin = limit_margin
        self._lo = {n: BY_PERCEPTOR[n].lower + limit_margin for n in self.joints}
        self._hi = {n: BY_PERCEPTOR[n].upper - limit_margin for n in self.joints}
        self.last: dict[str, float] = {n: 0.0 for n in self.joints}  # rad/s last sent, by joint

    def reset(self) -> None:
        """Forget the last commands (the server's joints are at rest after a new agent is created)."""
        self.last = {n: 0.0 for n in self.joints}

    def clamp_target(self, name: str, target: float) -> float:
        return min(max(target, self._lo[name]), self._hi[name])

    def command(self, measured: Mapping[str, float], targets: Mapping[str, float | None]
                ) -> dict[str, float]:
        """Velocities (rad/s) by EFFECTOR name for every joint of this bank.

        measured: perceived angles (rad) by perceptor name, from the message being answered.
        targets: rad by perceptor name; a joint with no target (missing or None) is stopped (0 rad/s).
        """
        out: dict[str, float] = {}
        for name in self.joints:
            target = targets.get(name)
            q = measured.get(name)
            if target is None or q is None:
                v = 0.0
            else:
                if not math.isfinite(target):
                    raise ValueError(f"servo target for {name} is not finite: {target!r}")
                q_eff = q + self.dt * self.last[name] if self.predict else q
                v = self.kp * (self.clamp_target(name, target) - q_eff)
                v = min(max(v, -self.vmax), self.vmax)
            self.last[name] = v
            out[BY_PERCEPTOR[name].effector] = v
        return out
