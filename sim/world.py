"""The simulated NAO: an ODE world built from a model file, stepped by the C layer (csrc/simcore.c).

    from sim.world import World
    w = World()                          # SimSpark defaults (sim.options.WorldOptions)
    w.reset(x=0, y=0, heading_deg=0)     # beam: torso at z 0.4, rest pose, drops onto the feet
    w.set_targets({"rlj3": 0.3})         # servo targets (rad), by name or as a 22-array
    w.step(50)                           # 50 physics steps (1 s at the default 0.02 s)
    s = w.sensors()                      # joints, IMU, foot force sensors, ground-truth torso pose
    w.fallen                             # latched fall flag (torso height / tilt thresholds)

The servo loop is the server's by default (WorldOptions.agent_loop = "server"): each step the
agent-side servo (sim/agent_servo.py, the bridge's) answers the perception the caller last saw,
printed as the server prints it, with the targets of this step, and the answer acts one step later
(a target shows in the perception two steps after the one it answered). sensors() is then that
perception (angles 0.01 deg, gyro / accelerometer / foot sensors to 2 decimals, the accelerometer at
the server's timing) beside the exact ground truth. "in-step" is the P servo inside the step.

Frames: world x, y, z with z up and the ground plane at z = 0. The robot's own frame is the
reference's: x = robot's right, y = forward, z = up. `heading_deg` is the direction the robot
faces (its +y), measured counter-clockwise from world +x, as SimSpark's beam for the left team.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from sim._build import load
from sim.agent_servo import VelocityServos
from sim.model import DEFAULT_MODEL, Model, load_model
from sim.options import WorldOptions

_LOOPS = {"in-step": "SIM_LOOP_IN_STEP", "server": "SIM_LOOP_SERVER", "external": "SIM_LOOP_EXTERNAL"}

class SimulationError(RuntimeError):
    """ODE failed or the state diverged; the world must be reset before stepping again."""


BEAM_Z = 0.4  # m, torso centre after a beam (SimSpark Soccer.AgentRadius)

# Names of the fields of one sensor frame (sizes per field; offsets come from the C layer).
FIELDS = ("time", "q", "dq", "effort", "target", "cmd", "gyro", "acc", "foot_force", "foot_cop",
          "foot_n", "torso_pos", "torso_quat", "torso_vel", "torso_angvel", "com", "fallen",
          "body_pos", "body_quat")


def frame_layout(n_joints: int, n_bodies: int, offsets: Mapping[str, int]) -> dict[str, tuple[int, tuple[int, ...]]]:
    """field -> (offset, shape) of one frame row."""
    J, B = n_joints, n_bodies
    shapes: dict[str, tuple[int, ...]] = {
        "time": (), "q": (J,), "dq": (J,), "effort": (J,), "target": (J,), "cmd": (J,),
        "gyro": (3,), "acc": (3,), "foot_force": (2, 3), "foot_cop": (2, 3), "foot_n": (2,),
        "torso_pos": (3,), "torso_quat": (4,), "torso_vel": (3,), "torso_angvel": (3,), "com": (3,),
        "fallen": (), "body_pos": (B, 3), "body_quat": (B, 4)}
    return {f: (int(offsets[f]), shapes[f]) for f in FIELDS}


def frame_field(frames: np.ndarray, layout: Mapping[str, tuple[int, tuple[int, ...]]], name: str) -> np.ndarray:
    """One field of a frame (1-D) or of a stack of frames (2-D, one row per step)."""
    off, shape = layout[name]
    n = math.prod(shape)
    part = frames[..., off:off + n]
    return part.reshape(frames.shape[:-1] + shape)


def quat_to_rot(q: Sequence[float]) -> np.ndarray:
    """ODE quaternion (w, x, y, z) -> 3x3 rotation matrix (body -> world)."""
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def heading_of(q: Sequence[float]) -> float:
    """Direction of the robot's forward axis (+y) projected on the ground, deg from world +x."""
    f = quat_to_rot(q)[:, 1]
    return math.degrees(math.atan2(f[1], f[0]))


@dataclass(frozen=True)
class Sensors:
    """Everything a robot reads (SI units), plus the simulator's ground truth. Arrays in the
    canonical joint order (Model.joint_names)."""
    time: float                # s since reset
    q: np.ndarray              # joint angles, rad (ODE hinge angle, SimSpark sign)
    dq: np.ndarray             # joint velocities, rad/s
    effort: np.ndarray         # joint torque on the child about the axis, N·m (motor + stop)
    target: np.ndarray         # servo targets, rad
    gyro: np.ndarray           # torso angular velocity in the torso frame, rad/s
    acc: np.ndarray            # (finite-difference acceleration - g) in the torso frame, m/s²
    foot_force: np.ndarray     # (2, 3) right, left: contact force on the foot, foot frame, N
    foot_cop: np.ndarray       # (2, 3) right, left: force-weighted contact point, foot frame rel. centre, m
    foot_contacts: np.ndarray  # (2,) contact points of each foot in the last step
    torso_pos: np.ndarray      # ground truth, world, m
    torso_quat: np.ndarray     # ground truth, world, (w, x, y, z)
    torso_vel: np.ndarray      # ground truth, world, m/s
    torso_angvel: np.ndarray   # ground truth, world, rad/s
    cmd: np.ndarray            # servo velocity commands in the hinge motors, rad/s
    com: np.ndarray            # ground truth whole-robot centre of mass, world, m
    fallen: bool

    @property
    def heading_deg(self) -> float:
        return heading_of(self.torso_quat)


class World:
    """One simulated NAO on a ground plane. Not thread-safe; one World per thread/process."""

    def __init__(self, options: WorldOptions | None = None, model: Model | str | Path | None = None) -> None:
        self.options = options or WorldOptions()
        self.model = model if isinstance(model, Model) else load_model(model or DEFAULT_MODEL)
        m = self.model
        self.ffi, self.lib = load()
        self._s = self.ffi.gc(self.lib.sim_new(), self.lib.sim_free)
        if self._s == self.ffi.NULL:
            raise MemoryError("sim_new failed")
        if len(m.bodies) > self.lib.SIM_MAX_BODIES or len(m.joints) > self.lib.SIM_MAX_JOINTS:
            raise ValueError(f"{m.path}: model too large for the C layer "
                             f"({len(m.bodies)} bodies / {len(m.joints)} joints)")
        self.joint_names: tuple[str, ...] = m.joint_names
        self.body_names: tuple[str, ...] = tuple(b.name for b in m.bodies)
        self.n_joints = len(m.joints)
        self._targets = np.zeros(self.n_joints)
        # zero-copy view of the C layer's target array (sim_t lives as long as the World)
        self._target_view = np.frombuffer(self.ffi.buffer(self._s.target, 8 * self.n_joints), dtype=np.float64)
        self._recorder: Any = None
        self.reset()

    # ------------------------------------------------------------------ building
    def _build(self, x: float, y: float, z: float, heading_deg: float) -> None:
        ffi, lib, s, o, m = self.ffi, self.lib, self._s, self.options, self.model
        lib.sim_destroy_world(s)
        s.broken = 0
        s.ode_messages = 0
        s.ode_error = b"\0"
        lib.dRandSetSeed(o.seed)
        w = lib.dWorldCreate()
        s.world = w
        lib.dWorldSetGravity(w, 0.0, 0.0, -o.gravity)
        lib.dWorldSetERP(w, o.world_erp)
        lib.dWorldSetCFM(w, o.world_cfm)
        lib.dWorldSetContactSurfaceLayer(w, o.surface_layer)
        lib.dWorldSetAutoDisableFlag(w, 1 if o.auto_disable else 0)
        lib.dWorldSetQuickStepNumIterations(w, o.quickstep_iterations)
        self._set_lcp(w)
        # A simple space keeps the collision order independent of addresses; only robot-ground
        # pairs are ever tested (dSpaceCollide2), which is SimSpark's disableInnerCollision.
        s.space = lib.dSimpleSpaceCreate(ffi.NULL)
        lib.dSpaceSetCleanup(s.space, 1)
        s.ground = lib.dCreatePlane(ffi.NULL, 0.0, 0.0, 1.0, 0.0)
        s.contacts = lib.dJointGroupCreate(0)

        yaw = math.radians(heading_deg - 90.0)   # model +y faces heading_deg
        c, sn = math.cos(yaw), math.sin(yaw)
        quat = ffi.new("dQuaternion", [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])

        def place(p: Sequence[float]) -> tuple[float, float, float]:
            return (x + c * p[0] - sn * p[1], y + sn * p[0] + c * p[1], z + p[2])

        def turn(v: Sequence[float]) -> tuple[float, float, float]:
            return (c * v[0] - sn * v[1], sn * v[0] + c * v[1], v[2])

        mass = ffi.new("dMass *")
        index: dict[str, int] = {}
        for i, b in enumerate(m.bodies):
            body = lib.dBodyCreate(w)
            lib.dMassSetZero(mass)
            if b.shape == "box":
                assert b.lengths is not None
                lib.dMassSetBoxTotal(mass, b.mass, *b.lengths)
            elif b.shape == "sphere":
                lib.dMassSetSphereTotal(mass, b.mass, b.radius)
            else:
                lib.dMassSetCapsuleTotal(mass, b.mass, 3, b.radius, b.length)   # 3 = along z
            lib.dBodySetMass(body, mass)
            lib.dBodySetPosition(body, *place(b.rest_pos))
            lib.dBodySetQuaternion(body, quat)
            if b.collider:
                if b.shape == "box":
                    g = lib.dCreateBox(s.space, *b.lengths)  # type: ignore[misc]
                elif b.shape == "sphere":
                    g = lib.dCreateSphere(s.space, b.radius)
                else:
                    g = lib.dCreateCapsule(s.space, b.radius, b.length)
                lib.dGeomSetBody(g, body)
                for side, foot in enumerate(m.feet):
                    if foot == b.name:
                        s.foot_geom[side] = g
            s.body[i] = body
            s.body_mass[i] = b.mass
            index[b.name] = i
        s.n_bodies = len(m.bodies)
        s.imu_body = index[m.imu_body]
        s.foot_body[0], s.foot_body[1] = index[m.feet[0]], index[m.feet[1]]

        hp = m.hinge
        for i, j in enumerate(m.joints):
            h = lib.dJointCreateHinge(w, ffi.NULL)
            lib.dJointAttach(h, s.body[index[j.child]], s.body[index[j.parent]])  # body1 = child
            lib.dJointSetHingeAnchor(h, *place(j.anchor))
            lib.dJointSetHingeAxis(h, *turn(j.axis))
            # ODE wants lo <= hi at every moment: hi first if it rises above the default (+inf)
            lib.dJointSetHingeParam(h, lib.dParamLoStop, j.lower)
            lib.dJointSetHingeParam(h, lib.dParamHiStop, j.upper)
            lib.dJointSetHingeParam(h, lib.dParamFMax, j.fmax)
            lib.dJointSetHingeParam(h, lib.dParamVel, 0.0)
            lib.dJointSetHingeParam(h, lib.dParamFudgeFactor, hp.fudge_factor)
            lib.dJointSetHingeParam(h, lib.dParamBounce, hp.bounce)
            lib.dJointSetHingeParam(h, lib.dParamCFM, hp.cfm)
            lib.dJointSetHingeParam(h, lib.dParamStopERP, hp.stop_erp)
            lib.dJointSetHingeParam(h, lib.dParamStopCFM, hp.stop_cfm)
            s.joint[i] = h
            s.vmax[i] = j.max_speed
            s.lo[i] = j.lower
            s.hi[i] = j.upper
        s.n_joints = len(m.joints)
        if o.fixed_torso:
            fj = lib.dJointCreateFixed(w, ffi.NULL)
            lib.dJointAttach(fj, s.body[s.imu_body], ffi.NULL)
            lib.dJointSetFixed(fj)

        s.dt = o.dt
        s.quickstep = 1 if o.solver == "quickstep" else 0
        s.kp = o.servo_kp
        s.agent_loop = getattr(lib, _LOOPS[o.agent_loop])
        VelocityServos.configure(ffi.addressof(s, "agent"), m, kp=o.servo_kp, dt=o.dt, predict=o.servo_predict)
        s.limit_quirk = 1 if o.limit_quirk else 0
        s.clamp_targets = 1 if o.clamp_targets else 0
        s.target_margin = o.target_margin
        s.lin_drag, s.ang_drag = o.linear_drag, o.angular_drag
        s.soft_erp, s.soft_cfm, s.slip = o.contact_soft_erp, o.contact_soft_cfm, o.contact_slip
        s.max_contacts = o.max_contacts
        s.gravity[0], s.gravity[1], s.gravity[2] = 0.0, 0.0, -o.gravity
        s.fall_height = o.fall_height
        s.fall_cos_tilt = math.cos(math.radians(o.fall_tilt_deg))
        if lib.sim_layout(s) != 0:
            raise ValueError(f"{m.path}: model does not fit the C layer's static limits")
        self._target_view[:] = self._targets
        lib.sim_sense(s)
        n_out = s.n_out
        self.layout = frame_layout(self.n_joints, s.n_bodies, {f: getattr(s, f"off_{f}") for f in FIELDS})
        # zero-copy view of the C frame (valid while the World lives)
        self._out = np.frombuffer(self.ffi.buffer(s.out, 8 * n_out), dtype=np.float64)

    def _set_lcp(self, w: Any) -> None:
        lib, o = self.lib, self.options
        mode = {"tree": lib.SIM_LCP_TREE, "dantzig": lib.SIM_LCP_DANTZIG, "check": lib.SIM_LCP_CHECK}[o.lcp]
        if o.lcp == "tree" and not lib.sim_lcp_available():
            mode = lib.SIM_LCP_DANTZIG        # Debian's libode: sim._build said so when it loaded
        if lib.sim_lcp_set(w, mode) != 0:
            raise ValueError(f"WorldOptions.lcp={o.lcp!r} needs the project's ODE build "
                             "(bash sim/ode/build_ode.sh); this process runs on Debian's libode")
        self.lcp = "tree" if mode == lib.SIM_LCP_TREE else o.lcp if mode == lib.SIM_LCP_CHECK else "dantzig"

    def lcp_stats(self) -> dict[str, float]:
        """What the step's LCP solver did since the last reset: islands solved by the tree solver, by
        ODE's Dantzig solver, fallbacks to it; with lcp="check", the islands compared and the largest
        |lambda_tree - lambda_dantzig| (N or N m) and that over max |lambda_dantzig|."""
        out = self.ffi.new("double[6]")
        self.lib.sim_lcp_stats(self._s.world, out)
        keys = ("tree", "dantzig", "fallbacks", "checks", "max_abs_diff", "max_rel_diff")
        return {k: float(out[i]) for i, k in enumerate(keys)}

    # ------------------------------------------------------------------ API
    def reset(self, x: float = 0.0, y: float = 0.0, heading_deg: float = 0.0, z: float = BEAM_Z,
              settle_s: float = 0.0, targets: Mapping[str, float] | Sequence[float] | np.ndarray | None = None) -> Sensors:
        """Rebuilds the robot in its rest pose with the torso centre at (x, y, z) facing heading_deg
        (a beam: at the default z = 0.4 the feet are 15 mm above the ground and the robot drops).
        Reseeds ODE, so a reset followed by the same inputs gives bit-identical results.
        settle_s > 0 then steps that long holding `targets` (default: all 0) and restarts the clock."""
        for name, v in (("x", x), ("y", y), ("z", z), ("heading_deg", heading_deg), ("settle_s", settle_s)):
            if not math.isfinite(v):
                raise ValueError(f"reset: {name} must be finite, got {v!r}")
        self._targets[:] = 0.0
        if targets is not None:
            self._targets[:] = self._target_array(targets)
        self._build(x, y, z, heading_deg)
        self._start = (x, y, heading_deg)
        if settle_s > 0:
            k = self.lib.sim_step(self._s, int(round(settle_s / self.options.dt)), self.ffi.NULL, self.ffi.NULL, 0)
            if k < 0:
                err = self.ffi.string(self._s.ode_error).decode(errors="replace").strip()
                raise SimulationError(f"reset: settling failed ({self._why(k)}): {err}")
            if self.options.agent_loop == "in-step":
                self._s.steps = 0
                self._s.time = 0.0
                self._s.fallen = 0
                self.lib.sim_sense(self._s)
            else:   # the server loop's pipeline (answer in flight, perception held) carries on
                self.lib.sim_restart_clock(self._s)
            p = self.torso_pos()
            self._start = (float(p[0]), float(p[1]), heading_of(self._out_field("torso_quat")))
        return self.sensors()

    def _target_array(self, targets: Mapping[str, float] | Sequence[float] | np.ndarray) -> np.ndarray:
        if isinstance(targets, Mapping):
            arr = self._targets.copy()
            for name, v in targets.items():
                arr[self.model.joint_index(name)] = float(v)
        else:
            arr = np.asarray(targets, dtype=np.float64)
            if arr.shape != (self.n_joints,):
                raise ValueError(f"targets: expected {self.n_joints} values in the order "
                                 f"{' '.join(self.joint_names)}, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError("targets: all values must be finite")
        return arr

    def set_targets(self, targets: Mapping[str, float] | Sequence[float] | np.ndarray) -> None:
        """Servo targets in rad: a {joint name: angle} map (others unchanged) or a full array in
        the canonical order. Targets beyond a joint's limits are allowed (the stop holds)."""
        arr = self._target_array(targets)
        self._targets[:] = arr
        self._target_view[:] = arr

    def set_velocities(self, velocities: Mapping[str, float] | Sequence[float] | np.ndarray) -> None:
        """agent_loop "external" only: velocity commands (rad/s) received for the next step, by name
        (the others keep their motor velocity) or as a full array; realised as the server does."""
        if self.options.agent_loop != "external":
            raise ValueError(f"set_velocities: needs WorldOptions(agent_loop='external'), this world's is "
                             f"{self.options.agent_loop!r} (use set_targets)")
        s = self._s
        if isinstance(velocities, Mapping):
            items = [(self.model.joint_index(n), float(v)) for n, v in velocities.items()]
        else:
            arr = np.asarray(velocities, dtype=np.float64)
            if arr.shape != (self.n_joints,):
                raise ValueError(f"set_velocities: expected {self.n_joints} values, got shape {arr.shape}")
            items = list(enumerate(float(v) for v in arr))
        if not all(math.isfinite(v) for _, v in items):
            raise ValueError("set_velocities: all values must be finite")
        for i, v in items:
            s.ext_vel[i] = v
            s.ext_have[i] = 1

    @property
    def answer(self) -> np.ndarray:
        """agent_loop "server": the velocities (rad/s) the agent sent in the last step, as the server
        reads them (6 decimals); they act in the next step."""
        return np.array([self._s.answer[i] for i in range(self.n_joints)])

    def joint_angles(self) -> np.ndarray:
        """The exact hinge angles now (rad; ground truth: in the server loop sensors().q is printed)."""
        lib, s = self.lib, self._s
        return np.array([lib.dJointGetHingeAngle(s.joint[i]) for i in range(self.n_joints)])

    def step(self, n: int = 1, targets: np.ndarray | None = None, stop_on_fall: bool = False) -> int:
        """Runs n physics steps (each options.dt). targets: None (hold the current targets) or an
        (n, 22) array, row k used in step k. Returns the steps done (< n only with stop_on_fall)."""
        if n < 0:
            raise ValueError(f"step: n must be >= 0, got {n}")
        tptr = self.ffi.NULL
        if targets is not None:
            t = np.ascontiguousarray(targets, dtype=np.float64)
            if t.shape != (n, self.n_joints):
                raise ValueError(f"step: targets must have shape ({n}, {self.n_joints}), got {t.shape}")
            if not np.all(np.isfinite(t)):
                raise ValueError("step: targets must be finite")
            tptr = self.ffi.cast("double *", t.ctypes.data)
        done = 0
        while done < n:
            chunk = n - done
            rptr = self.ffi.NULL
            if self._recorder is not None:
                buf = self._recorder._reserve(chunk)
                chunk = buf.shape[0]
                rptr = self.ffi.cast("double *", buf.ctypes.data)
            tp = tptr if targets is None else self.ffi.cast("double *", t[done:].ctypes.data)
            k = self.lib.sim_step(self._s, chunk, tp, rptr, 1 if stop_on_fall else 0)
            if k < 0:
                err = self.ffi.string(self._s.ode_error).decode(errors="replace").strip()
                raise SimulationError(f"step at t={self.time:.3f} s failed ({self._why(k)}): {err}; "
                                      "call reset() before stepping again")
            if self._recorder is not None:
                self._recorder._commit(k)
            done += k
            if k < chunk:
                break
        if targets is not None and done:
            self._targets[:] = t[done - 1]
        return done

    def _why(self, code: int) -> str:
        lib = self.lib
        return {lib.SIM_E_BROKEN: "world broken by an earlier error", lib.SIM_E_ODE: "ODE error",
                lib.SIM_E_DIVERGED: "simulation diverged"}.get(code, f"code {code}")

    @property
    def ode_messages(self) -> int:
        """ODE warnings (LCP solver etc.) counted during steps since the last reset."""
        return int(self._s.ode_messages)

    def push(self, force: Sequence[float], seconds: float) -> None:
        """Applies a constant world-frame force (N) at the torso centre for the next `seconds`."""
        f = [float(v) for v in force]
        if len(f) != 3 or not all(math.isfinite(v) for v in f) or not math.isfinite(seconds) or seconds < 0:
            raise ValueError(f"push: need 3 finite force components and seconds >= 0, got {force!r}, {seconds!r}")
        s = self._s
        s.push_force[0], s.push_force[1], s.push_force[2] = f
        s.push_steps = int(round(seconds / self.options.dt))

    def _out_field(self, name: str) -> np.ndarray:
        return frame_field(self._out, self.layout, name).copy()

    def frame(self) -> np.ndarray:
        """A copy of the current raw frame (see `layout`)."""
        return self._out.copy()

    def sensors(self) -> Sensors:
        frame = self._out.copy()          # one copy; the fields are views into it

        def f(name: str) -> np.ndarray:
            return frame_field(frame, self.layout, name)
        return Sensors(time=float(self._s.time), q=f("q"), dq=f("dq"), effort=f("effort"), target=f("target"),
                       gyro=f("gyro"), acc=f("acc"), foot_force=f("foot_force"), foot_cop=f("foot_cop"),
                       foot_contacts=f("foot_n").astype(int), torso_pos=f("torso_pos"),
                       torso_quat=f("torso_quat"), torso_vel=f("torso_vel"),
                       torso_angvel=f("torso_angvel"), cmd=f("cmd"), com=f("com"),
                       fallen=bool(self._s.fallen))

    def torso_pos(self) -> np.ndarray:
        return self._out_field("torso_pos")

    @property
    def fallen(self) -> bool:
        return bool(self._s.fallen)

    @property
    def fall_time(self) -> float | None:
        """s since reset when the fall was first detected, or None."""
        return float(self._s.fall_time) if self._s.fallen else None

    @property
    def time(self) -> float:
        """Simulated time since the last reset (s) = steps · dt."""
        return float(self._s.time)

    @property
    def steps(self) -> int:
        return int(self._s.steps)

    @property
    def start(self) -> tuple[float, float, float]:
        """(x, y, heading_deg) of the torso at the last reset (after settling)."""
        return self._start

    # ------------------------------------------------------------------ recording
    def record(self, recorder: Any | None) -> None:
        """Attach a sim.record.Recorder (every later step writes its frame into it) or None."""
        if recorder is not None:
            recorder._attach(self)
        self._recorder = recorder

    # ------------------------------------------------------------------ introspection (tests)
    def body_mass(self, name: str) -> tuple[float, np.ndarray, np.ndarray]:
        """(mass, centre offset, 3x3 inertia) read back from ODE."""
        m = self.ffi.new("dMass *")
        self.lib.dBodyGetMass(self._s.body[self.model.body_index(name)], m)
        inertia = np.array([[m.I[r * 4 + c] for c in range(3)] for r in range(3)])
        return float(m.mass), np.array([m.c[0], m.c[1], m.c[2]]), inertia

    def body_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        b = self._s.body[self.model.body_index(name)]
        p, q = self.lib.dBodyGetPosition(b), self.lib.dBodyGetQuaternion(b)
        return np.array([p[0], p[1], p[2]]), np.array([q[0], q[1], q[2], q[3]])

    def hinge(self, name: str) -> dict[str, Any]:
        """Anchor (on both bodies), axis, angle and ODE parameters of a hinge, read back from ODE."""
        lib, h = self.lib, self._s.joint[self.model.joint_index(name)]
        a1, a2, ax = (self.ffi.new("dVector3") for _ in range(3))
        lib.dJointGetHingeAnchor(h, a1)
        lib.dJointGetHingeAnchor2(h, a2)
        lib.dJointGetHingeAxis(h, ax)
        params = {p: lib.dJointGetHingeParam(h, getattr(lib, f"dParam{p}"))
                  for p in ("LoStop", "HiStop", "FMax", "FudgeFactor", "Bounce", "CFM", "StopERP", "StopCFM")}
        handles = [self._s.body[i] for i in range(len(self.body_names))]
        bodies = [self.body_names[handles.index(lib.dJointGetBody(h, k))] for k in (0, 1)]
        return {"anchor": np.array(list(a1)[:3]), "anchor2": np.array(list(a2)[:3]),
                "axis": np.array(list(ax)[:3]), "angle": lib.dJointGetHingeAngle(h),
                "params": params, "bodies": bodies}

    def describe(self) -> dict[str, Any]:
        """What a recording needs to be self-contained: options, shapes, names, layout."""
        return {
            "options": self.options.to_dict(),
            "model": str(self.model.path.name),
            "provenance": self.model.provenance,
            "joint_names": list(self.joint_names),
            "body_names": list(self.body_names),
            "bodies": [{"name": b.name, "shape": b.shape, "lengths": b.lengths, "radius": b.radius,
                        "length": b.length, "collider": b.collider} for b in self.model.bodies],
            "layout": {k: [v[0], list(v[1])] for k, v in self.layout.items()},
            "n_out": int(self._s.n_out),
            "start": list(self._start),
        }

    def describe_json(self) -> str:
        return json.dumps(self.describe())
