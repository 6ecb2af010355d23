"""The agent-side position servo on the server's velocity effectors: one implementation
(sim/csrc/agent_servo.c) for both the bridge to the real rcssserver3d (sim/simspark/device.py) and
our simulator's server loop (WorldOptions(agent_loop="server"), run inside the C step).

The server's hinge effectors take a velocity (rad/s, written to ODE dParamVel, clamped to
6.1395 rad/s, ignored while the joint is at or beyond a stop). A RoboCup 3D agent turns a position
target into that velocity with a P loop on the angle it perceived:

    v = clamp(kp * (r - q_eff), +-vmax),   r = target clamped LIMIT_MARGIN_RAD inside the stops

Latency. A command sent in reply to the message stamped T is realised at the start of the next
server cycle and first shows in the message stamped T + 0.04; meanwhile the previous command is
still moving the joint. With `predict=True` the servo applies the P law to the angle the joint will
have when the new command takes effect, q_eff = q + dt * v_previous (the previous command is what
the joint moves at during the step in between); without it q_eff = q, and the loop sees two cycles
of delay (the closed loop z^2 - z + kp*dt = 0 rings for kp*dt > 1/4). sim/simspark/README.md
("Servo gain and lead under the two-cycle delay") has the measured tracking of both.

Limits. The server ignores a command while the joint is at or beyond a stop and keeps the old
velocity, so a joint driven into a stop can stay pinned: targets are clamped to the range shrunk by
`limit_margin` (0.5 deg) on each side.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

from sim._build import load
from sim.base.robot import SIMSPARK_CYCLE_S
from sim.model import DEFAULT_MODEL, Model, load_model
from sim.options import WorldOptions

__all__ = ["DEFAULT_KP", "CYCLE_S", "LIMIT_MARGIN_RAD", "AGENT_VMAX", "VelocityServos", "wire_velocity"]

DEFAULT_KP: float = WorldOptions().servo_kp   # 1/s, the simulator's default (the same loop on both)
CYCLE_S = SIMSPARK_CYCLE_S                    # server cycle (one dWorldStep of 20 ms)
LIMIT_MARGIN_RAD = math.radians(0.5)
AGENT_VMAX = 6.1395                           # rad/s: the agent's clamp, the reference's motor limit

_MODEL: Model | None = None


def _model() -> Model:
    global _MODEL
    if _MODEL is None:
        _MODEL = load_model(DEFAULT_MODEL)
    return _MODEL


def wire_velocity(v: float) -> float:
    """v as the agent's message carries it (6 decimals) and the server reads it back."""
    return float(load()[1].agent_wire_velocity(float(v)))


class VelocityServos:
    """P loops for a set of joints: position targets in, effector velocities out (both by name)."""

    def __init__(self, joints: Iterable[str] | None = None, *, kp: float = DEFAULT_KP,
                 vmax: float = AGENT_VMAX, dt: float = CYCLE_S, predict: bool = True,
                 limit_margin: float = LIMIT_MARGIN_RAD, model: Model | None = None) -> None:
        m = model or _model()
        by_name = {j.name: j for j in m.joints}
        self.joints = tuple(joints) if joints is not None else m.joint_names
        for name in self.joints:
            if name not in by_name:
                raise KeyError(f"unknown joint {name!r}")
        for label, v in (("kp", kp), ("vmax", vmax), ("dt", dt)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"VelocityServos: {label} must be finite and > 0, got {v!r}")
        if kp * dt >= 1.0:
            # With prediction the pole is 1 - kp*dt: it oscillates beyond 1 and is unstable from 2;
            # without prediction the two-cycle loop is unstable from kp*dt = 1.
            raise ValueError(f"VelocityServos: kp*dt = {kp * dt:.3g} >= 1 would overshoot every cycle")
        if not (math.isfinite(limit_margin) and limit_margin >= 0):
            raise ValueError(f"VelocityServos: limit_margin must be finite and >= 0, got {limit_margin!r}")
        self.kp, self.vmax, self.dt, self.predict = float(kp), float(vmax), float(dt), bool(predict)
        self.limit_margin = limit_margin
        self.effectors = tuple(by_name[n].effector for n in self.joints)
        self._lo = {n: by_name[n].lower + limit_margin for n in self.joints}
        self._hi = {n: by_name[n].upper - limit_margin for n in self.joints}
        self._ffi, self._lib = load()
        n = len(self.joints)
        if n > self._lib.AGENT_SERVO_MAX:
            raise ValueError(f"VelocityServos: at most {self._lib.AGENT_SERVO_MAX} joints, got {n}")
        a = self._ffi.new("agent_servo_t *")
        a.n, a.kp, a.vmax, a.dt, a.predict = n, self.kp, self.vmax, self.dt, 1 if self.predict else 0
        for i, name in enumerate(self.joints):
            a.lo[i], a.hi[i] = self._lo[name], self._hi[name]
        self._a = a
        self._q = self._ffi.new("double[]", max(n, 1))
        self._t = self._ffi.new("double[]", max(n, 1))
        self._have = self._ffi.new("unsigned char[]", max(n, 1))
        self._v = self._ffi.new("double[]", max(n, 1))

    @staticmethod
    def configure(a: Any, model: Model, *, kp: float, dt: float, predict: bool,
                  vmax: float = AGENT_VMAX, limit_margin: float = LIMIT_MARGIN_RAD) -> None:
        """Fill a C agent_servo_t (the one inside the simulator's sim_t) with the same settings a
        VelocityServos over all of `model`'s joints has."""
        a.n, a.kp, a.vmax, a.dt, a.predict = len(model.joints), float(kp), float(vmax), float(dt), 1 if predict else 0
        for i, j in enumerate(model.joints):
            a.lo[i], a.hi[i] = j.lower + limit_margin, j.upper - limit_margin
            a.last[i] = 0.0

    @property
    def last(self) -> dict[str, float]:
        """rad/s last sent, by joint."""
        return {n: float(self._a.last[i]) for i, n in enumerate(self.joints)}

    def reset(self) -> None:
        """Forget the last commands (the server's joints are at rest after a new agent is created)."""
        for i in range(len(self.joints)):
            self._a.last[i] = 0.0

    def clamp_target(self, name: str, target: float) -> float:
        return min(max(target, self._lo[name]), self._hi[name])

    def command(self, measured: Mapping[str, float], targets: Mapping[str, float | None]
                ) -> dict[str, float]:
        """Velocities (rad/s) by EFFECTOR name for every joint of this bank.

        measured: perceived angles (rad) by perceptor name, from the message being answered.
        targets: rad by perceptor name; a joint with no target (missing or None) is stopped (0 rad/s).
        """
        q, t, have = self._q, self._t, self._have
        for i, name in enumerate(self.joints):
            target = targets.get(name)
            m = measured.get(name)
            if target is None or m is None:
                have[i] = 0
                q[i] = t[i] = 0.0
                continue
            if not math.isfinite(target):
                raise ValueError(f"servo target for {name} is not finite: {target!r}")
            have[i] = 1
            q[i], t[i] = m, target
        self._lib.agent_servo_command(self._a, q, t, have, self._v)
        return {e: float(self._v[i]) for i, e in enumerate(self.effectors)}
