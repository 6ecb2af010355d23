"""The bridge's position servos on the server's velocity effectors: `sim.agent_servo`, the one
implementation our simulator's server loop also runs (WorldOptions(agent_loop="server")), so that a
teacher tuned in our simulator meets the same servo on the real server. See sim/agent_servo.py for
the law, the prediction and the limit margin."""
from __future__ import annotations

from sim.agent_servo import AGENT_VMAX, CYCLE_S, DEFAULT_KP, LIMIT_MARGIN_RAD, VelocityServos, wire_velocity

__all__ = ["DEFAULT_KP", "CYCLE_S", "LIMIT_MARGIN_RAD", "AGENT_VMAX", "VelocityServos", "wire_velocity"]
