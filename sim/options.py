"""World options. The defaults are the RoboCup 3D server's (rcssserver3d 0.7.3 / SimSpark 0.3.2),
as written down in sim/reference/physics.json; every departure is an explicit option."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

from sim.base.robot import TICK_S

SOLVERS = ("step", "quickstep")


@dataclass(frozen=True)
class WorldOptions:
    # --- integration (physics.json physics_engine) ---
    dt: float = TICK_S                # s; one step per controller tick (SimSpark: one dWorldStep of 0.02 s per cycle)
    solver: str = "step"              # "step" = dWorldStep (SimSpark), "quickstep" = dWorldQuickStep
    quickstep_iterations: int = 20    # only for solver="quickstep" (ODE's default)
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
    servo_kp: float = 25.0            # 1/s: rad/s commanded per rad of error (kp·dt = 0.5 at 20 ms)
    limit_quirk: bool = True          # SimSpark: commands ignored while a joint is at/beyond a stop
    clamp_targets: bool = True        # servo targets clamped to the joint range (as agents and the firmware do)
    target_margin: float = 1e-3       # rad inside each stop; 0 lets the quirk lock a joint at its stop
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
        if not self.servo_kp * self.dt < 2.0:
            # q += kp dt (target - q) per step: overshoots for kp dt > 1, diverges for kp dt >= 2
            raise bad("servo_kp", f"kp dt must be < 2 (the P servo diverges), i.e. < {2.0 / self.dt:g} 1/s at dt {self.dt:g} s")
        if self.solver not in SOLVERS:
            raise bad("solver", f"must be one of {', '.join(SOLVERS)}")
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
