"""World options. The defaults are the RoboCup 3D server's (rcssserver3d 0.7.3 / SimSpark 0.3.2),
as written down in sim/reference/physics.json, including its agent loop (timing.cycle_order);
every departure is an explicit option."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from sim.base.robot import TICK_S

SOLVERS = ("step", "quickstep")
# Who turns servo targets into the hinge motors' velocities:
#   "server":   the server's agent loop. The agent-side servo (sim/agent_servo.py, the bridge's own)
#               answers each perception, printed as the server prints it (angles 0.01 deg, gyro and
#               accelerometer 2 decimals), and the server realises the answer at the start of the
#               next cycle: it first shows in the perception two cycles (0.04 s) after the one it
#               answered, exactly as on rcssserver3d.
#   "in-step":  a P servo inside the physics step on the exact angle, no delay, no quantisation.
#   "external": no servo: World.set_velocities() commands the motors as an agent's effector
#               messages do (the server side alone; the ODE stand-in server of the tests).
AGENT_LOOPS = ("server", "in-step", "external")
# How dWorldStep's LCP is solved (sim/ode/README.md): the same LCP and the same solution either way.
#   "tree":    the project's ODE build: an exact tree-structured elimination (ODE's Dantzig code for
#              the bounded rows only); with Debian's libode (no build) this quietly is "dantzig".
#   "dantzig": ODE's dense Dantzig solver on the whole matrix, as rcssserver3d runs it.
#   "check":   both on every step, the tree's answer used; World.lcp_stats() has the difference.
LCP_SOLVERS = ("tree", "dantzig", "check")


@dataclass(frozen=True)
class WorldOptions:
    # --- integration (physics.json physics_engine) ---
    dt: float = TICK_S                # s; one step per controller tick (SimSpark: one dWorldStep of 0.02 s per cycle)
    solver: str = "step"              # "step" = dWorldStep (SimSpark), "quickstep" = dWorldQuickStep
    quickstep_iterations: int = 20    # only for solver="quickstep" (ODE's default)
    lcp: str = "tree"                 # solver="step": how its LCP is solved, see LCP_SOLVERS
    gravity: float = 9.81             # m/s², along -z
    world_cfm: float = 1e-5
    world_erp: float = 0.2            # never set by SimSpark: ODE's default
    surface_layer: float = 0.001      # m, dWorldSetContactSurfaceLayer
    auto_disable: bool = True         # SimSpark: on, ODE's default thresholds (see sim/README.md)
    # --- robot-ground contacts (physics.json contact_surfaces.resulting_pairs_derived.agent_vs_ground) ---
    contact_soft_erp: float = 0.4
    contact_soft_cfm: float = 1e-4
    contact_slip: float = 5e-3
    max_contacts: int = 4             # per geom pair
    # --- drag on every body (physics.json drag.agent_parts) ---
    linear_drag: float = 0.01         # N·s/m
    angular_drag: float = 0.01        # N·m·s/rad
    # --- servos ---
    agent_loop: str = "server"        # see AGENT_LOOPS
    servo_kp: float = 40.0            # 1/s: rad/s commanded per rad of error (kp·dt = 0.8 at 20 ms; measured
                                      # best under the server loop, sim/simspark/README.md)
    servo_predict: bool = True        # server loop: the P law on the angle predicted for when the command acts
    limit_quirk: bool = True          # SimSpark: commands ignored while a joint is at/beyond a stop
    clamp_targets: bool = True        # in-step: servo targets clamped to the joint range (as agents and the firmware do)
    target_margin: float = 1e-3       # in-step: rad inside each stop; 0 lets the quirk lock a joint at its stop
                                      # (the server loop uses the bridge's servo and its 0.5 deg margin)
    # --- fall detection ---
    fall_height: float = 0.25         # m: torso centre below this = fallen (standing: 0.385)
    fall_tilt_deg: float = 50.0       # torso z axis more than this from vertical = fallen
    # --- reproducibility / test rigs ---
    seed: int = 0                     # dRandSetSeed before every run (QuickStep reorders randomly)
    fixed_torso: bool = False         # hold the torso in place with a fixed joint (robot on a stand)
    extra: dict[str, Any] = field(default_factory=dict)  # reserved, must stay empty

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> ValueError:
            return ValueError(f"WorldOptions.{name}: {why}, got {getattr(self, name)!r}")
        for name in ("dt", "gravity", "servo_kp", "fall_height"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise bad(name, "must be a finite number > 0")
        for name in ("world_cfm", "world_erp", "surface_layer", "contact_soft_erp", "contact_soft_cfm",
                     "contact_slip", "linear_drag", "angular_drag", "target_margin"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise bad(name, "must be a finite number >= 0")
        if self.agent_loop not in AGENT_LOOPS:
            raise bad("agent_loop", f"must be one of {', '.join(AGENT_LOOPS)}")
        if self.agent_loop == "server" and self.servo_kp * self.dt >= 1.0:
            raise bad("servo_kp", f"times dt must be < 1 in the server loop (the agent servo's bound), dt = {self.dt}")
        if not self.servo_kp * self.dt < 2.0:
            # q += kp dt (target - q) per step: overshoots for kp dt > 1, diverges for kp dt >= 2
            raise bad("servo_kp", f"kp dt must be < 2 (the P servo diverges), i.e. < {2.0 / self.dt:g} 1/s at dt {self.dt:g} s")
        if self.solver not in SOLVERS:
            raise bad("solver", f"must be one of {', '.join(SOLVERS)}")
        if self.lcp not in LCP_SOLVERS:
            raise bad("lcp", f"must be one of {', '.join(LCP_SOLVERS)}")
        if not 1 <= self.max_contacts <= 4:
            raise bad("max_contacts", "must be 1..4")
        if not 0 < self.fall_tilt_deg <= 180:
            raise bad("fall_tilt_deg", "must be in (0, 180]")
        if self.quickstep_iterations < 1:
            raise bad("quickstep_iterations", "must be >= 1")
        if not 0 <= self.seed < 2**32:
            raise bad("seed", "must be in [0, 2^32)")
        if self.extra:
            raise bad("extra", "unknown options")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d.pop("extra")
        return d
