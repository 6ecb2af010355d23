"""The robot's facts, in one place: the NAO's joints, their bus nodes, limits and speeds, and the tick.

Every other copy is made from this module or checked against it:

| fact | here | made from it / checked against it |
|---|---|---|
| joint names, effectors, axes, anchors, limits, speeds | `JOINTS` (read from sim/reference/nao_model.json, the transcription of SimSpark's rsg files) | teachers/nao_joints.py and sim/simspark/joints.py re-export it; sim/nao_type0.json is made from the same reference (`python -m sim.make_model --check`) and checked against `JOINTS` (tests/sim/test_robot_facts.py) |
| C joint table (names, limits in 1e-4 rad), joint indices, CPG default joints, tick | `JOINTS`, `CPG_JOINTS`, `TICK_US` | firmware/proto/proto_robot.h, generated: `python -m sim.base.gen_c` (`--check` in the tests) |
| servo node ids, the DBC's target ranges | `Joint.node`, `Joint.lower_raw`/`upper_raw` | firmware/proto/cpgwalk.dbc (SERVO_CMD_*, CTRL_TEACH), checked in tests/sim/test_robot_facts.py; the EDS is made from the DBC (`python -m sim.bus.eds --check`) |
| the tick (20 ms) and the oscillator sub-steps | `TICK_S`, `TICK_US`, `SUBSTEPS` | every Python default (`tick_s: float = TICK_S`); the ODE world's step `sim.options.WorldOptions.dt` defaults to it and `hil run` refuses a world whose step is not the tick |

One edit each:

- **A joint into (or out of) the CPG's default set**: edit `CPG_JOINTS` below, then run
  `python -m sim.base.gen_c` (rewrites firmware/proto/proto_robot.h, which the firmware's
  `ctrl_default_config` reads). A teacher file names its own joints (its columns), and `hil run`
  passes those as `--joints`; `CPG_JOINTS` is the set when none is given.
- **The tick**: edit `TICK_US` below and run `python -m sim.base.gen_c`. `SUBSTEPS` follows (1 ms
  oscillator steps); the ODE world's step and the SimSpark bridge follow `TICK_S` (the official
  server's cycle is fixed at 20 ms: `hil run --sim simspark` refuses another tick).
- **A joint of the robot** (a new model): sim/reference/nao_model.json (the upstream transcription),
  then `python -m sim.make_model`, the DBC (a SERVO_CMD/SERVO_STATE/EMCY/HB per node, a CTRL_TEACH
  slot) and `python -m sim.bus.eds`, `python -m sim.base.gen_c`; the tests name what is missing.

Sign convention (SimSpark's, not Aldebaran's): pitch axes are +x (the robot's right), so lj3 > 0
swings the leg forward, lj4 < 0 bends the knee, lj5 > 0 lifts the toes.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass

from sim.base.paths import NAO_REFERENCE

# --- timing -------------------------------------------------------------------------------------
TICK_US = 20_000
"""The controller's tick, us: one SYNC, one CPG step, one servo command per node (SimSpark's cycle)."""
TICK_S = TICK_US / 1e6
SUBSTEP_US = 1_000
"""The oscillators' integration step inside a tick (firmware/core/README.md: 20 ms ticks, 1 ms steps)."""
SUBSTEPS = TICK_US // SUBSTEP_US
SIMSPARK_CYCLE_S = 0.02
"""The official server's cycle (rcssserver3d: one 20 ms dWorldStep per cycle; not ours to change):
`hil run --sim simspark` needs TICK_S == SIMSPARK_CYCLE_S."""

# --- bus nodes (CANopen node ids; firmware/proto/proto.h, the DBC) ------------------------------
NODE_SERVO_FIRST = 1          # servo node = joint index + 1
NODE_IMU = 23
NODE_FOOT_R = 24
NODE_FOOT_L = 25
NODE_CTRL = 32

LIMIT_RAW_PER_RAD = 10_000    # CAN joint angles are 1e-4 rad (SERVO_CMD.target, CTRL_TEACH.teach_*)

# The CPG's default joints: hip, knee, ankle pitch of both legs (the rhythm is taken from rlj3).
CPG_JOINTS: tuple[str, ...] = ("rlj3", "rlj4", "rlj5", "llj3", "llj4", "llj5")

# What each joint is (our words; the reference has the numbers).
_WHAT: dict[str, str] = {
    "hj1": "head yaw", "hj2": "head pitch (+ = look up)",
    "raj1": "right shoulder pitch (+ = raise arm)", "raj2": "right shoulder roll",
    "raj3": "right elbow yaw", "raj4": "right elbow roll",
    "laj1": "left shoulder pitch (+ = raise arm)", "laj2": "left shoulder roll",
    "laj3": "left elbow yaw", "laj4": "left elbow roll",
    "rlj1": "right hip yaw-pitch", "rlj2": "right hip roll", "rlj3": "right hip pitch (+ = leg forward)",
    "rlj4": "right knee pitch (- = bend)", "rlj5": "right ankle pitch (+ = toes up)", "rlj6": "right ankle roll",
    "llj1": "left hip yaw-pitch", "llj2": "left hip roll", "llj3": "left hip pitch (+ = leg forward)",
    "llj4": "left knee pitch (- = bend)", "llj5": "left ankle pitch (+ = toes up)", "llj6": "left ankle roll",
}


@dataclass(frozen=True)
class Joint:
    index: int                          # position in every joint array; bus node = index + 1
    perceptor: str                      # SimSpark's name in (HJ (n NAME) (ax DEG)); also ours
    effector: str                       # SimSpark's velocity command (NAME VEL)
    parent: str
    child: str
    anchor: tuple[float, float, float]  # m, torso frame at rest
    axis: tuple[float, float, float]    # torso frame at rest, as the rsg prints it (hip yaw-pitch not renormalised)
    lower_deg: float
    upper_deg: float
    max_speed_rad_s: float              # the hinge's velocity clamp (setJointMaxSpeed1)
    what: str

    @property
    def name(self) -> str:
        return self.perceptor

    @property
    def node(self) -> int:
        return NODE_SERVO_FIRST + self.index

    @property
    def lower(self) -> float:
        return math.radians(self.lower_deg)

    @property
    def upper(self) -> float:
        return math.radians(self.upper_deg)

    @property
    def lower_raw(self) -> int:
        """The lower limit in 1e-4 rad, rounded inwards (a target inside is inside the true range)."""
        return math.ceil(self.lower * LIMIT_RAW_PER_RAD)

    @property
    def upper_raw(self) -> int:
        return math.floor(self.upper * LIMIT_RAW_PER_RAD)


def _load() -> tuple[Joint, ...]:
    ref = json.loads(NAO_REFERENCE.read_text())
    return tuple(
        Joint(k, j["perceptor"], j["effector"], j["parent_body(ODE body2)"], j["child_body(ODE body1)"],
              tuple(j["anchor_rel_torso_m"]), tuple(j["axis_model_frame"]), j["lower_deg"], j["upper_deg"],
              j["max_abs_speed_rad_s"], _WHAT[j["perceptor"]])
        for k, j in enumerate(ref["joints"]))


JOINTS: tuple[Joint, ...] = _load()
"""The type-0 NAO's 22 hinges in SimSpark's perceptor order (head, right arm, left arm, right leg,
left leg): the order of every joint array in cpgwalk, and of the servo nodes on the bus."""
JOINT_NAMES: tuple[str, ...] = tuple(j.perceptor for j in JOINTS)
BY_NAME: dict[str, Joint] = {j.perceptor: j for j in JOINTS}
BY_EFFECTOR: dict[str, Joint] = {j.effector: j for j in JOINTS}

HINGE_MAX_SPEED_RAD_S = math.radians(351.77)
"""SimSpark's hinge speed clamp for every joint (hingejoint.rsg: 351.77 deg/s, the fastest real NAO
motor); the ankles (lj5, lj6) take naorobottypes.rb's 6.1395 rad/s instead, see `Joint.max_speed_rad_s`."""
SLOWEST_MAX_SPEED_RAD_S = min(j.max_speed_rad_s for j in JOINTS)
"""The lowest clamp of any joint (6.1395 rad/s, the ankles'): what a one-number servo model uses."""

# Robot type 4 adds toe hinges; their names are known so that a type-4 message decodes.
TYPE4_TOE_JOINTS: dict[str, str] = {"rlj7": "rle7", "llj7": "lle7"}


def joint_index(name: str) -> int:
    """rlj3 -> 12; KeyError (naming the joint) for an unknown name."""
    if name not in BY_NAME:
        raise KeyError(f"unknown joint {name!r} (known: {' '.join(JOINT_NAMES)})")
    return BY_NAME[name].index


def _check() -> None:
    # Facts that others rely on without saying: fail at import, not in a far-away test.
    if len(set(JOINT_NAMES)) != len(JOINTS) or any(n not in BY_NAME for n in CPG_JOINTS):
        raise ValueError("sim.base.robot: joint names not unique or a CPG joint unknown")
    if TICK_US % SUBSTEP_US or not 1_000 <= TICK_US <= 100_000:
        raise ValueError("sim.base.robot: the tick must be 1..100 ms in whole sub-steps (the core's range)")
    if NODE_SERVO_FIRST + len(JOINTS) > NODE_IMU:
        raise ValueError("sim.base.robot: the servo nodes run into the IMU's node id")


_check()
