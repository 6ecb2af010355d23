"""python -m hil demo: the whole product over the HIL - learn a walk from a teacher on the CAN bus,
hand over to the CPG, walk 25 m on the CPG alone; `--starts N` adds the acceptance walks.

    python -m hil demo                                   # learn (robot on the test stand), walk 25 m
    python -m hil demo --starts 5                        # ... and the 5 acceptance walks
    python -m hil demo --learn-on ground                 # learn while the teacher walks the robot
    python -m hil acceptance --nv-dir out/demo/learn/nv  # the acceptance walks from stored parameters
    python -m hil demo --sim simspark --launch-server --starts 10   # the walks on rcssserver3d (below)

1. learn (`hil run --scenario learn` machinery): bus, simulator and cpgwalk-fw come up; the
   teacher is streamed over CAN (CTRL_TEACH) to the controller, which learns online (its own
   adaptive oscillators, no optimizer) and passes the teacher through to the servos meanwhile;
   once it says the teacher is no longer needed it is switched to free running (F = 0) and its
   parameters are stored (CTRL_CMD store). By default the robot hangs on a test stand
   (hil/gantry.py) while it learns: the controller has no sensory input into the CPG, so what it
   learns does not depend on the robot (the same parameters come out of a run on the ground, where
   the open-loop teacher may walk the robot into a fall long before the CPG has locked: the example
   gait fell at 54.6 s of a learning run that locks at 80 s). The handover (teacher -> CPG output
   blend, then F = 0) is measured on the bus: the largest step of the servo targets per tick
   against the teacher's own largest step.
2. walk: the robot stands on the ground; a fresh controller, the stored parameters. Soft start
   (default, hil/softstart.py): the teacher player blends the robot from standing into the gait
   (1 s) through the controller's pass-through, then CTRL_CMD load + free_run at the tick whose
   teacher instant is the stored one (no jump); from there the CPG alone, no teacher on the bus,
   until 25 m, a fall or the time limit. --hard-start: cpgwalk-fw --load from the first tick, the
   robot settled in the CPG's first posture (many mid-stride postures do not survive that).
   The teacher's non-zero posture joints (metadata) are taught as constant columns: the firmware's
   home posture for the other joints is 0 and cannot be set from outside (see cpg_teacher).
3. acceptance (`--starts N`): the same walk from N start conditions (teachers.walk_eval: beam
   heading, leg joint offsets while settling, a small push), each against: no fall, lateral drift
   <= 1.5 m, average speed >= 0.8 m/s over the 25 m.

On the real server (`--sim simspark`, with `--launch-server` an installed rcssserver3d is started
for every run in a private network namespace; else a running one at --host/--server-port): the
learning stays on our simulator's test stand and the learned parameters (the firmware's store)
carry over to the walks on the server. Why: the controller has no sensory input into the CPG, so
what it learns does not depend on the robot (learning over the bus on the server gives the same
switch time, issue 12), and the server has no test stand to hold a robot that a half-learned CPG
would walk into a fall. The walks run on the server, placed on a lane by the trainer (a 25 m
straight centred on the 30 m x 20 m field), in PlayOn, measured by the server's own ground truth
(its monitor port; the pose estimate is reported beside it with its error); a referee move ends
a walk with an error. The acceptance starts there face the lane within +-15 deg and get no push
(the server has no external force for an agent); the verdict is issue 12's: >= 1.0 m/s,
|lateral drift| <= 0.5 m, no fall, 25 m.

Figures (in --out): fig2_rhythm.png (the paper's figure 2 from this run: the rhythm oscillator, from
a shadow of the controller that reproduces every bus target bit for bit, against the teaching
signal from the bus, and the error/frequency/K over time), fig3_joints.png (teacher against the
CPG's servo targets per joint during the walk, from the bus log), handover.png (per joint, targets
on the bus around the handover), fig5_strip.png (snapshots of the walk), path.png (torso from
above), reflex.png (the heading reflex: its estimate against the true heading, the hip yaw-pitch
targets, the lateral offset; when the teacher walks with one), acceptance_paths.png (with --starts). The last line of output is the summary line:
`walked <D> m in <T> s (<V> m/s), lateral drift <L> m, falls <N>`.

An earlier run's outputs in the same --out are moved into <out>/previous/ first (hil/outputs.py).

Exit status: 0 done (`acceptance`: and every start passed; `demo` reports the verdicts but does not
fail on them), 1 a run failed (or, for `acceptance`, a start failed), 2 bad usage or input, 3 the
controller did not reach free running within --learn-s, 130 / 143 / 129 interrupted by SIGINT /
SIGTERM / SIGHUP (as `hil run`: the interrupted run's outputs are complete).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from hil import outputs, signals
from sim.base.paths import REPO_ROOT
from sim.base.robot import TICK_S

GOAL_M = 25.0
MAX_DRIFT_M = 1.5
MIN_SPEED = 0.8
# issue 12's acceptance on the real server: 10 starts, each 25 m, >= 1.0 m/s, |lateral drift| <= 0.5 m, no fall
SERVER_MIN_SPEED, SERVER_MAX_DRIFT_M = 1.0, 0.5
SERVER_HEADING_SPAN = 15.0    # deg: server starts face the lane within this (25 m fit on the field only along it)
# what each part of the demo writes into --out (`acceptance` alone reads learn/nv and learned.json):
# an earlier run's are moved into <out>/previous/ first (hil/outputs.py), never mixed with a new run's
LEARN_OUTPUTS = ("learn", "learned.json", "teacher_cpg.csv", "fig2_rhythm.png", "handover.png")
WALK_OUTPUTS = ("walk", "demo.json", "fig3_joints.png", "fig5_strip.png", "path.png", "reflex.png")
ACCEPTANCE_OUTPUTS = ("start*", "acceptance.json", "acceptance_paths.png")


def default_teacher() -> Path:
    """The committed teacher (teachers.default_teacher(): a new default there follows here)."""
    from teachers import default_teacher as committed
    return committed()


class DemoError(RuntimeError):
    def __init__(self, message: str, code: int = 1) -> None:
        super().__init__(message)
        self.code = code


@dataclasses.dataclass
class DemoOptions:
    teacher: Path = dataclasses.field(default_factory=default_teacher)
    out: Path = Path("out/demo")
    learn_on: str = "stand"            # stand (held on the test stand) | ground
    learn_s: float = 150.0             # limit for reaching free running, simulated s
    after_s: float = 3.0               # keep the learn run going this long after F = 0 (handover)
    start_phase: float = 0.0           # teacher phase the stored parameters (and so the walk) start from
    walk_m: float = GOAL_M
    walk_s: float = 60.0               # time limit of a walk, simulated s
    settle_s: float = 1.0
    starts: int = 0
    seed: int = 0                      # start conditions (CLI default: teachers.walk_eval's held-out seed)
    bus: str = "auto"
    port: int = 43113
    group: str = "239.74.163.2"
    nv_dir: Optional[Path] = None      # acceptance only: reuse stored parameters (no learning)
    hold_posture: bool = True          # teach the teacher's non-zero posture joints as constant columns
    soft_start: bool = True            # walks start from standing through the teacher's blend-in (softstart.py)
    servo_kp: Optional[float] = None   # simulator servo gain (default: the teacher's open_loop.servo_kp, else the simulator's)
    loop: Optional[dict] = None        # the simulator's servo loop, WorldOptions keywords (default: the teacher's open_loop)
    reflex: bool = True                # walks run the firmware's heading reflex when the teacher names one
    heading_reflex: Any = None         # teachers.heading.HeadingParams the walks use (from the teacher), or None
    compare_open_loop: bool = True     # acceptance: also play the teacher open loop from each start
    sim: str = "ode"                   # where the walks run: ode, or simspark (learning stays on ode's test stand)
    server: dict = dataclasses.field(default_factory=dict)   # hil.run.RunConfig fields of the server (server_opts)
    peer_timeout_s: float = 1.0        # a controller or simulator silent for this long ends a run (a loaded machine: more)
    min_speed: Optional[float] = None  # acceptance limits (default: MIN_SPEED / MAX_DRIFT_M, on the server issue 12's)
    max_drift: Optional[float] = None
    gif: bool = False
    progress: bool = True


@dataclasses.dataclass
class Walk:
    label: str
    distance: float
    time: float                # s: when walk_m was reached, else the duration
    reached: bool
    lateral: float             # m, at the goal (or the end)
    heading_deg: float
    fell: bool
    fall_time: Optional[float]
    first_step: float          # rad: largest jump of the first target from the settled posture
    wall_s: float
    out: Path
    summary: dict[str, Any]
    lines: list[str] = dataclasses.field(default_factory=list)
    t_cpg: float = 0.0         # s: from here on the CPG alone (after the soft start's ramp)
    phase0: float = 0.0        # teacher phase (periods) at t = 0 of the soft start
    cpg_part: tuple[float, float] = (0.0, 0.0)   # m, s walked on the CPG alone (after t_cpg)
    limits: tuple[float, float] = (MIN_SPEED, MAX_DRIFT_M)   # m/s, m: the verdict's speed and drift limits

    @property
    def speed(self) -> float:
        return self.distance / self.time if self.time > 0 else 0.0

    def line(self) -> str:
        return (f"walked {self.distance:.2f} m in {self.time:.2f} s ({self.speed:.3f} m/s), "
                f"lateral drift {self.lateral:+.2f} m, falls {int(self.fell)}")

    def verdict(self, goal: float = GOAL_M) -> tuple[bool, list[str]]:
        why = []
        if self.fell:
            why.append(f"fell at {self.fall_time:.2f} s")
        if not self.reached:
            why.append(f"did not reach {goal:g} m")
        min_speed, max_drift = self.limits
        if abs(self.lateral) > max_drift:
            why.append(f"lateral drift {abs(self.lateral):.2f} m > {max_drift:g} m")
        if self.speed < min_speed:
            why.append(f"speed {self.speed:.3f} m/s < {min_speed:g} m/s")
        return not why, why


def _say(msg: str) -> None:
    print(msg, flush=True)


def _teacher(path: Path) -> Any:
    from teachers.teacher_file import read_teacher
    return read_teacher(path)


def cpg_teacher(tch: Any, out: Path) -> tuple[Any, Path, list[str]]:
    """The teacher as the controller is taught it: the file's columns, plus a constant column for
    every joint of its `posture` metadata that is not 0. Why: the joints the CPG does not drive
    hold the firmware's home posture, which is 0 and cannot be set from outside (cpgwalk-fw has no
    option for it), and the posture matters (the example teachers.walk6 with its arms at 0 instead
    of its shoulder pitch fell within 23 s where it otherwise walked 60 s, open loop). A constant
    column is learned as the readout's offset alone (error 0), so the controller holds it.
    Returns (teacher, its file, the held joints); the file is the original when nothing is added."""
    import dataclasses as dc
    from teachers import metadata
    from teachers.teacher_file import write_teacher
    posture = metadata.posture(tch)
    held = [j for j, v in posture.items() if j not in tch.joints and abs(v) > 1e-9]
    if not held:
        return tch, Path(tch.path), []
    from sim.bus.protocol import Protocol
    order = Protocol().joint_names
    held.sort(key=order.index)
    q = np.hstack([tch.q, np.tile([float(posture[j]) for j in held], (tch.q.shape[0], 1))])
    meta = dict(tch.metadata)
    meta["held_by_cpg"] = " ".join(held) + " (constant columns from the posture metadata, added by hil.demo)"
    t2 = dc.replace(tch, joints=tuple(tch.joints) + tuple(held), q=q, metadata=meta)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "teacher_cpg.csv"
    write_teacher(path, t2)
    return _teacher(path), path, held


def teacher_loop(tch: Any) -> dict:
    """The servo loop the teacher was tuned and measured in (its open_loop metadata:
    teachers.walk_eval.loop_of), as WorldOptions keywords; {} = the simulator's defaults."""
    from teachers import metadata
    from teachers.walk_eval import loop_of
    return loop_of(metadata.open_loop_figures(tch))


def teacher_reflex(tch: Any) -> Any:
    """The heading reflex the teacher was tuned and measured with (its heading_reflex metadata:
    teachers.heading.HeadingParams), or None for a teacher that walks open loop."""
    from teachers import metadata
    return metadata.heading_reflex(tch)


def reflex_fw_args(o: DemoOptions) -> tuple[str, ...]:
    """cpgwalk-fw's options for the walks' heading reflex (firmware/core/hdg.h)."""
    return ("--heading-reflex", o.heading_reflex.option()) if o.heading_reflex is not None else ()


def world_options(o: DemoOptions) -> Any:
    from sim.options import WorldOptions
    return WorldOptions(**{**(o.loop or {}), **({} if o.servo_kp is None else {"servo_kp": o.servo_kp})})


def _run_cfg(o: DemoOptions, on_server: bool = False, **kw: Any) -> Any:
    """A run of the demo; `on_server`: on rcssserver3d when the walks go there (o.sim)."""
    from hil.run import RunConfig
    srv = dict(o.server, sim="simspark", blend_in_s=0.0) if (on_server and o.sim == "simspark") else {}
    return RunConfig(bus=o.bus, port=o.port, group=o.group, teacher=o.teacher, settle_s=o.settle_s,
                     progress=o.progress, world_options=world_options(o), peer_timeout_s=o.peer_timeout_s, **srv, **kw)


def limits(o: DemoOptions) -> tuple[float, float]:
    """(min speed m/s, max |lateral drift| m) of the acceptance verdict."""
    dflt = (SERVER_MIN_SPEED, SERVER_MAX_DRIFT_M) if o.sim == "simspark" else (MIN_SPEED, MAX_DRIFT_M)
    return (o.min_speed if o.min_speed is not None else dflt[0], o.max_drift if o.max_drift is not None else dflt[1])


def server_conditions(conds: Sequence[Any]) -> list[Any]:
    """The start conditions on the server: the same seeded joint offsets while settling, the heading
    brought within +-SERVER_HEADING_SPAN of the lane ((h mod 2 span) - span; the nominal start stays
    at 0), no push (the server has no external force for an agent)."""
    out = []
    for c in conds:
        h = 0.0 if c.index == 0 else (c.heading_deg % (2 * SERVER_HEADING_SPAN)) - SERVER_HEADING_SPAN
        out.append(dataclasses.replace(c, heading_deg=h, push_n=(0.0, 0.0, 0.0), push_s=0.0))
    return out


def open_loop(o: DemoOptions, tch: Any, cond: Any, phase0: float) -> Any:
    """The teacher itself played open loop in the simulator (no bus, no controller) from the same
    start condition, blended in as the soft start does: what the CPG walk is to be compared with."""
    import dataclasses as dc
    from sim.world import World
    from teachers.walk_eval import play, teacher_targets
    w = World(world_options(o))
    return play(w, teacher_targets(tch, w.joint_names), o.walk_s, dc.replace(cond, phase0=phase0),
                ramp_s=teacher_ramp_s(tch), reflex=o.heading_reflex)


# ---------------------------------------------------------------------------------------- learn
@dataclasses.dataclass
class Learned:
    nv_dir: Path
    t_free: float              # simulated s from the first teacher sample to F = 0
    wall_free: float           # wall s of the run up to F = 0
    store_index: int           # 0-based tick index whose output a loaded controller starts with
    start_posture: dict[str, float]
    t_store: float             # teacher time of that tick (phase reference of the walk)
    handover: dict[str, Any]
    shadow_mismatch: int
    shadow_compared: int
    omega: float
    summary: dict[str, Any]
    shadow_trace: Any = None   # teachers.trace.LearnTrace of the shadow controller
    bus: Any = None            # hil.bustrace.BusTrace of the learning run
    teacher_full: Any = None   # (n, m) the teacher at every tick instant


def learn(o: DemoOptions, tch: Any) -> Learned:
    from hil.bustrace import read_bus_log
    from hil.gantry import Gantry
    from hil.run import run_hil
    from hil.shadow import shadow
    from teachers.playback import LoopedTeacher

    out = o.out / "learn"
    state: dict[str, Any] = {"t_free": None, "wall0": None, "wall_free": None}

    def on_tick(a: Any) -> None:
        if state["wall0"] is None:
            state["wall0"] = time.perf_counter()
        if state["t_free"] is None and int(a.status["mode"]) == 3:
            state["t_free"] = a.t
            state["wall_free"] = time.perf_counter() - state["wall0"]

    def stop(world: Any) -> bool:
        return state["t_free"] is not None and world.time >= state["t_free"] + max(o.after_s, 1.5 * tch.period)

    # on the stand the robot settles standing straight (the held joints at their posture) and is lifted
    # at once: a gait's first posture need not even stand (a mid-stride split falls while settling)
    stand_pose = {j: float(tch.column(j)[0]) for j in tch.joints if float(np.ptp(tch.column(j))) < 1e-9}
    cfg = _run_cfg(o, scenario="learn", seconds=o.learn_s + o.after_s + tch.period, out=out, store_slot=0, gif=False,
                   store_phase=o.start_phase, start_posture=stand_pose if o.learn_on == "stand" else None,
                   plant_wrap=(lambda w: Gantry(w)) if o.learn_on == "stand" else None, stop_when=stop)
    res = run_hil(cfg, on_tick=on_tick)
    for line in res.lines:
        _say("  " + line)
    if res.interrupted is not None:
        raise signals.Interrupted(res.interrupted)   # its outputs are complete; the demo stops
    if not res.ok:
        raise DemoError(f"learning run failed: {res.error}")
    if state["t_free"] is None:
        st = res.summary.get("ctrl_status") or {}
        raise DemoError(f"the controller did not reach free running within --learn-s {o.learn_s:g} s (mode "
                        f"{st.get('mode')}, stage {st.get('stage')}, error {st.get('error')})", 3)
    bt = read_bus_log(out / "bus.log")
    joints = tuple(tch.joints)
    rhythm = "rlj3" if "rlj3" in joints else joints[0]
    full = LoopedTeacher(tch).at(bt.t)
    sh = shadow(bt, joints, rhythm, tch.period, full)
    stores = [k for k, cmd, _ in bt.commands if cmd == 4]
    if not stores:
        raise DemoError("learning run: no store command on the bus")
    # the store is done before the tick it precedes: a loaded controller's first output is that tick's
    store_index = stores[0] - 1
    cols = [bt.col(j) for j in joints]
    posture = {j: float(bt.targets[store_index, c]) for j, c in zip(joints, cols)}
    return Learned(out / "nv", float(state["t_free"]), float(state["wall_free"]), store_index, posture,
                   float(bt.t[store_index]), handover_figures(bt, joints, full, state["t_free"], tch.period),
                   sh.mismatched_ticks, sh.compared_ticks, float(res.summary["ctrl_status"]["omega"]),
                   res.summary, sh.trace, bt, full)


def handover_figures(bt: Any, joints: Sequence[str], full: np.ndarray, t_free: float, period: float) -> dict[str, Any]:
    """The handover, measured on the bus: where the targets leave the teacher (the blend) up to
    F = 0 plus 2 periods; the largest target step per tick there against the teacher's own
    largest step per tick (over a whole period), and the largest difference between a target
    step and the teacher's step at the same instant."""
    cols = [bt.col(j) for j in joints]
    tg = bt.targets[:, cols]
    tb = bt.teacher[:, cols]
    k_free = int(np.searchsorted(bt.t, t_free - 1e-9))
    dev = np.abs(tg - tb) > 1.5e-4   # beyond the wire's rounding: no longer the teacher passed through
    dev[np.isnan(tb)] = True
    first = np.flatnonzero(dev.any(axis=1))
    k_blend = int(first[0]) if first.size else k_free
    per = max(2, int(round(period / bt.tick_s)))
    lo, hi = max(1, k_blend - per), min(bt.n, k_free + 2 * per + 1)
    steps = np.abs(np.diff(tg[lo - 1:hi], axis=0))
    t_steps = np.abs(np.diff(full[lo - 1:hi], axis=0))
    own = np.abs(np.diff(full[: max(per + 1, k_blend)], axis=0)).max(axis=0)
    excess = np.abs(np.diff(tg[lo - 1:hi], axis=0) - np.diff(full[lo - 1:hi], axis=0))
    j = int(np.argmax(steps.max(axis=0)))
    return {"t_blend": float(bt.t[k_blend]), "t_free": float(t_free), "window": [float(bt.t[lo]), float(bt.t[hi - 1])],
            "max_step": float(steps.max()), "max_step_joint": joints[j],
            "teacher_max_step": float(own.max()), "teacher_max_step_joint": joints[int(np.argmax(own))],
            "per_joint_max_step": {jn: float(v) for jn, v in zip(joints, steps.max(axis=0))},
            "per_joint_teacher_step": {jn: float(v) for jn, v in zip(joints, own)},
            "max_excess_step": float(excess.max()), "teacher_step_in_window": float(t_steps.max())}


# ---------------------------------------------------------------------------------------- walk
def teacher_ramp_s(tch: Any) -> float:
    """The blend-in time the teacher was evaluated with (its open_loop, else search metadata), else 1 s."""
    from teachers import metadata
    return metadata.ramp_s(tch, 1.0)


def walk(o: DemoOptions, tch: Any, nv_dir: Path, posture: dict[str, float], t_store: float, out: Path, label: str,
         cond: Any = None, pictures: bool = True) -> Walk:
    """One walk from standing on the stored parameters. Soft start (default): the teacher player
    blends the robot into the gait and hands over to the CPG (hil/softstart.py); else the loaded
    CPG runs from the first tick, the robot settled in its first posture (`posture`)."""
    from hil.run import run_hil
    from hil.softstart import SoftStart
    from sim.bus.protocol import Protocol
    from sim.rollout import outcome

    joints = tuple(tch.joints)
    held = {j: float(tch.column(j)[0]) for j in joints if float(np.ptp(tch.column(j))) < 1e-9}
    soft = SoftStart(Protocol(), tch, joints, held, t_store, ramp_s=teacher_ramp_s(tch)) if o.soft_start else None
    start = dict(held) if soft is not None else dict(posture)
    pushes: list[tuple[int, Any]] = []
    heading = 0.0
    if cond is not None:
        heading = cond.heading_deg
        for j, v in cond.joint_offset.items():
            start[j] = start.get(j, 0.0) + v
        if cond.push_s > 0:
            pushes.append((int(round(cond.push_at_s / TICK_S)) + 1, cond))
    goal: dict[str, Any] = {"t": None, "lat": None, "dist": None}

    def before(k: int, world: Any) -> None:
        for kp, c in pushes:
            if k == kp:
                world.push(c.push_n, c.push_s)

    def stop(world: Any) -> bool:
        r = outcome(world)
        if goal["t"] is None and r.distance >= o.walk_m:
            goal.update(t=world.time, lat=r.lateral, dist=r.distance)
            return True
        return bool(world.fallen)

    cfg = _run_cfg(o, True, scenario="free", seconds=o.walk_s, out=out, nv_dir=nv_dir, load_slot=0, heading_deg=heading,
                   start_posture=start, before_tick=before, stop_when=stop, pictures=pictures, gif=o.gif and pictures,
                   extra=soft, fw_load=soft is None, fw_args=reflex_fw_args(o))
    w0 = time.perf_counter()
    res = run_hil(cfg)
    wall = time.perf_counter() - w0
    if res.interrupted is not None:
        raise signals.Interrupted(res.interrupted)
    if not res.ok:
        raise DemoError(f"{'the walk' if label == 'walk' else 'the walk from ' + label} failed: {res.error}")
    s = res.summary
    tg = np.array([x[5] for x in res.trace]) if res.trace else np.zeros((0, len(joints)))
    if soft is not None:
        kh = soft.handover_tick   # step of the targets into the CPG's first tick
        step = float(np.max(np.abs(tg[kh - 1] - tg[kh - 2]))) if tg.shape[0] >= kh else float("nan")
        t_cpg = soft.t_handover
    else:
        step = max((abs(v - start.get(j, 0.0)) for j, v in zip(joints, tg[0])), default=float("nan")) if tg.size else float("nan")
        t_cpg = 0.0
    reached = goal["t"] is not None
    dist = float(goal["dist"]) if reached else float(s["distance_m"])
    t_end = float(goal["t"]) if reached else float(s["sim_seconds"])
    if s["fell"] and s.get("fall_time_s") is not None:
        t_end = float(s["fall_time_s"])
    lat = float(goal["lat"]) if reached else float(s["lateral_m"])
    # the part on the CPG alone: from the handover to the end, along the start heading
    from sim.record import load_recording
    rec = load_recording(out / "run.npz")
    tr, tp = rec.field("time"), rec.field("torso_pos")
    x0, y0, h0 = rec.meta["start"]
    fwd = (tp[:, 0] - x0) * math.cos(math.radians(h0)) + (tp[:, 1] - y0) * math.sin(math.radians(h0))
    k = int(np.searchsorted(tr, t_cpg + 1e-9))
    cpg_part = (float(dist - fwd[min(k, fwd.size - 1)]), float(t_end - t_cpg))
    return Walk(label, dist, t_end, reached, lat, float(s["heading_change_deg"]), bool(s["fell"]), s.get("fall_time_s"),
                step, wall, out, s, res.lines, t_cpg, (soft.offset / soft.period) if soft is not None else 0.0,
                cpg_part, limits(o))


def actuator_limits(npz: Path, joints: Sequence[str], t_from: float) -> dict[str, dict[str, float]]:
    """What the simulator says about the servos during the walk (from t_from on), per joint: the
    share of steps at the velocity clamp (|commanded velocity| within 0.1 % of max_speed), at the
    motor's torque limit (|effort| >= 95 % of FMax), and the tracking error target - angle (RMS).
    A servo at its limits cannot follow a faster or larger gait: that bounds the walking speed."""
    from sim.model import load_model
    from sim.record import load_recording
    rec = load_recording(npz)
    model = load_model()
    names = list(rec.meta["joint_names"])
    sel = rec.field("time") >= t_from
    cmd, eff, q, tg = (rec.field(f)[sel] for f in ("cmd", "effort", "q", "target"))
    out = {}
    for j in joints:
        i = names.index(j)
        jm = model.joints[i]
        out[j] = {"at_speed_limit_pct": float(100 * np.mean(np.abs(cmd[:, i]) >= 0.999 * jm.max_speed)),
                  # the server reports no joint torque (NaN in its recording)
                  "at_torque_limit_pct": (float(100 * np.mean(np.abs(eff[:, i]) >= 0.95 * jm.fmax))
                                          if np.all(np.isfinite(eff[:, i])) else None),
                  "tracking_rms_rad": float(np.sqrt(np.mean((tg[:, i] - q[:, i]) ** 2)))}
    return out


# ---------------------------------------------------------------------------------------- figures
def walk_fig3(walk_log: Path, tch: Any, t_store: float, t_cpg: float, joints: Sequence[str],
              path: Path) -> dict[str, Optional[float]]:
    """fig 3 of the walk: teacher against the CPG's servo targets (bus log) from the instant t_cpg
    the CPG took over, the teacher taken at the phase the stored parameters continue from
    (t_store at t_cpg). Returns the per-joint RMS (% of amplitude; None: a held joint)."""
    from hil.bustrace import read_bus_log
    from teachers.metrics import MIN_AMPLITUDE_RAD, amplitude, rms_percent
    from teachers.plots import plot_fig3
    from teachers.playback import LoopedTeacher
    from teachers.trace import LearnTrace
    bt = read_bus_log(walk_log)
    cols = [bt.col(j) for j in joints]
    out = bt.targets[:, cols]
    ok = np.all(np.isfinite(out), axis=1) & (bt.t >= t_cpg - 1e-9)
    t = bt.t[ok]
    out = out[ok]
    ref = LoopedTeacher(tch).at(t - t_cpg + t_store)
    amp = amplitude(LoopedTeacher(tch).at(np.arange(0, tch.period, 0.001)))
    moving = amp >= MIN_AMPLITUDE_RAD
    rms: list[Optional[float]] = [float(v) if mv else None
                                  for v, mv in zip(rms_percent(out, ref, np.where(moving, amp, 1.0)), moving)]
    n = t.size
    mv = [i for i in range(len(joints)) if moving[i]]   # held joints are not plotted (a flat line)
    tr = LearnTrace(joints=tuple(joints[i] for i in mv), period=tch.period, t=t, teach=ref[:, mv], out=out[:, mv],
                    gen_y=np.zeros(n),
                    mode=np.full(n, 3, dtype=np.int8), stage=np.zeros(n, dtype=np.int8), omega=np.full(n, np.nan),
                    k=np.zeros(n), err=np.zeros(n), rhythm_joint=0, t_locked=None, t_off=float(t[0]))
    plot_fig3(tr, path, rms_pct=[rms[i] for i in mv],
              title="Walk on the CPG alone: teacher (red) against the servo targets on the bus (blue), per joint (cf. figure 3)")
    return dict(zip(joints, rms))


def handover_plot(L: Learned, joints: Sequence[str], path: Path) -> None:
    """Per joint, the servo targets on the bus against the teacher around the two steps of the
    handover: the blend (targets leave the teacher for the CPG's readouts) and F = 0."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from sim.base import atomic
    bt, h = L.bus, L.handover
    full = L.teacher_full[:, [list(L.shadow_trace.joints).index(j) for j in joints]]
    wins = [(h["t_blend"] - 0.6, h["t_blend"] + 1.9, "blend: the output leaves the teacher for the CPG"),
            (h["t_free"] - 1.0, h["t_free"] + 1.5, "teacher off, F = 0")]
    fig, axs = plt.subplots(len(joints), 2, figsize=(12, 1.5 * len(joints) + 1.4), sharex="col", squeeze=False)
    for c, (a, b, what) in enumerate(wins):
        sel = (bt.t >= a) & (bt.t <= b)
        for i, j in enumerate(joints):
            ax = axs[i, c]
            ax.plot(bt.t[sel], full[sel, i], color="tab:red", lw=3, alpha=0.5, label="teacher")
            ax.plot(bt.t[sel], bt.targets[sel, bt.col(j)], ".-", color="tab:blue", lw=0.8, ms=3, label="servo target (bus)")
            ax.axvline(h["t_blend"] if c == 0 else h["t_free"], color="k", ls="--", lw=1)
            if c == 0:
                ax.set_ylabel(f"{j}, rad", fontsize=8)
            ax.grid(alpha=0.3)
        axs[0, c].set_title(what, fontsize=10)
        axs[-1, c].set_xlabel("simulated time, s")
    axs[0, 1].legend(loc="upper right", fontsize=8)
    fig.suptitle(f"Handover teacher -> CPG on the bus: largest target step {h['max_step']:.4f} rad/tick "
                 f"(teacher's own largest {h['teacher_max_step']:.4f} rad/tick), largest step difference "
                 f"from the teacher {h['max_excess_step']:.4f} rad", fontsize=10)
    fig.tight_layout()
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=90)
    plt.close(fig)


def server_line(w: Walk) -> str:
    """A walk on the server: the ground truth it was measured with, beside the pose estimate."""
    s = w.summary
    est, err, tr = s.get("estimate") or {}, s.get("estimate_error") or {}, s.get("truth") or {}
    if s.get("pose") != "truth" or not est:
        return "measured by the pose estimate (no monitor: no ground truth)"
    pct = err.get("distance_pct")
    return (f"ground truth (monitor) from ({tr['start'][0]:+.2f}, {tr['start'][1]:+.2f}, {tr['start'][2]:+.1f} deg); "
            f"pose estimate {est['distance_m']:.2f} m, lateral {est['lateral_m']:+.2f} m, falls {int(est['fell'])}: error "
            f"{err['distance_m']:+.3f} m" + (f" ({pct:+.2f} %)" if pct is not None else "")
            + f", lateral {err['lateral_m']:+.3f} m, heading {err['heading_deg']:+.1f} deg")


def acceptance_plot(walks: list[Walk], path: Path, max_drift: float = MAX_DRIFT_M) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from sim.record import load_recording
    from sim.base import atomic
    fig, ax = plt.subplots(figsize=(9, 4.5))
    for w in walks:
        rec = load_recording(w.out / "run.npz")
        tp = rec.field("torso_pos")
        x0, y0, h0 = rec.meta["start"]   # the start frame of every figure: the pose after settling
        h = math.radians(h0)
        d = tp[:, :2] - np.array([x0, y0])
        fwd = d[:, 0] * math.cos(h) + d[:, 1] * math.sin(h)
        lat = -d[:, 0] * math.sin(h) + d[:, 1] * math.cos(h)
        ok, _ = w.verdict()
        ax.plot(fwd, lat, lw=1.5, label=f"{w.label}: {'pass' if ok else 'FAIL'}")
        if w.fell:
            ax.plot(fwd[-1], lat[-1], "rx", ms=10, mew=2)
    ax.axhspan(-max_drift, max_drift, color="tab:green", alpha=0.08, label=f"|drift| <= {max_drift:g} m")
    ax.axvline(GOAL_M, color="k", ls="--", lw=1)
    ax.set_xlabel("forward along the start heading, m")
    ax.set_ylabel("lateral (left +), m")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title("Acceptance walks on the learned CPG, teacher off: torso paths from above, start frame")
    fig.tight_layout()
    with atomic.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    plt.close(fig)


# ---------------------------------------------------------------------------------------- main flow
class StageClock:
    """Wall time per stage of the demo: mark(name) gives the time since the last mark to `name`
    (summed over repeats); mark(name, part) moves `part` s of it to `name`, the rest to the next mark."""

    def __init__(self) -> None:
        self.stages: dict[str, float] = {}
        self._t = time.perf_counter()
        self._carry = 0.0
        self.printed = False

    def mark(self, name: str, part: Optional[float] = None) -> None:
        now = time.perf_counter()
        dt = now - self._t + self._carry
        take = dt if part is None else min(max(part, 0.0), dt)
        self.stages[name] = round(self.stages.get(name, 0.0) + take, 3)
        self._carry = dt - take
        self._t = now

    def line(self) -> str:
        return ", ".join(f"{k} {v:.1f} s" for k, v in self.stages.items()) + f"; total {sum(self.stages.values()):.1f} s"


def run_demo(o: DemoOptions, do_learn: bool = True, do_walk: bool = True,
             acceptance_fails: bool = False) -> tuple[int, dict[str, Any]]:
    """The demo; returns (exit status, the report of demo.json). A failed acceptance start makes
    the status 1 only with acceptance_fails (python -m hil acceptance); the demo reports it.
    The stage times are printed at the end, also of a demo that fails."""
    clock = StageClock()
    try:
        return _run_demo(o, clock, do_learn, do_walk, acceptance_fails)
    finally:
        if not clock.printed and clock.stages:
            _say("demo: stage times so far (wall): " + clock.line())


def _run_demo(o: DemoOptions, clock: "StageClock", do_learn: bool, do_walk: bool,
              acceptance_fails: bool) -> tuple[int, dict[str, Any]]:
    from sim import render
    from sim.record import load_recording
    from teachers.playback import LoopedTeacher
    from sim.base import atomic
    from teachers.plots import plot_fig2
    from teachers.walk_eval import start_conditions

    from hil.run import RunConfig
    from teachers.teacher_file import check_ticks
    src = _teacher(o.teacher)   # its metadata are checked as it is read (teachers/metadata.py)
    check_ticks(src, RunConfig.tick_s)   # before anything is written: the controller's tick
    o.out.mkdir(parents=True, exist_ok=True)
    moved = outputs.set_aside(o.out, (LEARN_OUTPUTS if do_learn else ()) + (WALK_OUTPUTS if do_walk else ())
                              + ACCEPTANCE_OUTPUTS)
    if moved:
        _say(f"demo: the earlier run's outputs in {o.out} moved to {o.out / outputs.PREVIOUS}/")
    tch, taught, held = cpg_teacher(src, o.out) if o.hold_posture else (src, Path(o.teacher), [])
    o = dataclasses.replace(o, teacher=taught, loop=o.loop if o.loop is not None else teacher_loop(src),
                            heading_reflex=teacher_reflex(src) if o.reflex else None)
    from teachers.walk_eval import loop_record
    try:
        servo = loop_record(world_options(o).to_dict())
    except ValueError as e:
        raise DemoError(f"demo: {e}", 2) from None
    joints = tuple(tch.joints)
    report: dict[str, Any] = {"teacher": str(src.path), "taught": str(taught), "period_s": tch.period,
                              "joints": list(joints), "held_by_cpg": held, "learn_on": o.learn_on,
                              "servo_loop": servo,
                              "heading_reflex": o.heading_reflex.to_json() if o.heading_reflex is not None else None}
    _say(f"demo: teacher {src.path} ({tch.period:.4f} s period, {1 / tch.period:.2f} Hz), CPG joints "
         f"{' '.join(j for j in joints if j not in held)}"
         + (f"; posture held through the CPG (constant columns, {taught}): "
            + ", ".join(f"{j} {tch.column(j)[0]:+.3f} rad" for j in held) if held else ""))
    _say(f"demo: simulator servo loop {servo['agent_loop']}, gain {servo['servo_kp']:g} 1/s"
         + (", prediction" if servo["agent_loop"] == "server" and servo["servo_predict"] else "")
         + (" (the teacher's)" if o.servo_kp is None else ""))
    if o.heading_reflex is not None:
        _say(f"demo: walks with the firmware's heading reflex (gyro yaw -> hip yaw-pitch toe-out; gain, gain_i, u_max "
             f"{o.heading_reflex.option()}, the teacher's): the one sensory feedback, on posture joints, not the CPG")
    learned: Optional[Learned] = None
    if do_learn:
        _say(f"demo: 1/3 learning over the HIL, robot {'held on the test stand' if o.learn_on == 'stand' else 'on the ground'}")
        clock.mark("prepare")
        learned = learn(o, tch)
        clock.mark("learn: HIL run", learned.summary.get("wall_seconds") or 0.0)
        clock.mark("learn: bus log, shadow")
        h = learned.handover
        report["learn"] = {"sim_s": learned.t_free, "wall_s": learned.wall_free, "omega": learned.omega,
                           "handover": h, "shadow_mismatched_ticks": learned.shadow_mismatch,
                           "shadow_compared_ticks": learned.shadow_compared, "store_tick_index": learned.store_index,
                           "t_store": learned.t_store, "fell_while_learning": bool(learned.summary["fell"])}
        _say(f"demo: learning time {learned.t_free:.2f} s simulated, {learned.wall_free:.2f} s wall "
             f"(teacher on the bus until the controller no longer needed it; the paper: 1.5 h); "
             f"omega {learned.omega:.3f} rad/s (teacher {2 * math.pi / tch.period:.3f})")
        _say(f"demo: handover: targets leave the teacher at {h['t_blend']:.2f} s (blend), F = 0 at {h['t_free']:.2f} s; "
             f"largest target step {h['max_step']:.4f} rad/tick ({h['max_step_joint']}) against the teacher's own "
             f"largest {h['teacher_max_step']:.4f} rad/tick ({h['teacher_max_step_joint']}): ratio "
             f"{h['max_step'] / h['teacher_max_step']:.3f}; largest difference from the teacher's step at the same "
             f"instant {h['max_excess_step']:.4f} rad")
        _say(f"demo: shadow controller (the same core fed with the bus's inputs) = firmware on "
             f"{learned.shadow_compared - learned.shadow_mismatch}/{learned.shadow_compared} ticks, bit for bit")
        plot_fig2(learned.shadow_trace, o.out / "fig2_rhythm.png",
                  title=f"Learning over the HIL: rhythm generator vs {joints[learned.shadow_trace.rhythm_joint]} "
                        "from the bus (cf. the paper's figure 2)")
        handover_plot(learned, [j for j in joints if j not in held], o.out / "handover.png")
        clock.mark("learn: figures")
        nv_dir, posture, t_store = learned.nv_dir, learned.start_posture, learned.t_store
        meta = {"posture": posture, "t_store": t_store, "teacher": str(o.teacher), "period": tch.period}
        with signals.deferred():
            atomic.write_text(o.out / "learned.json", json.dumps(meta, indent=2))
    else:
        nv_dir = o.nv_dir or (o.out / "learn" / "nv")
        mpath = nv_dir.parent.parent / "learned.json"
        if not nv_dir.is_dir() or not any(nv_dir.iterdir()):
            raise DemoError(f"{nv_dir}: no stored parameters (run python -m hil demo first)", 2)
        if not mpath.exists():
            raise DemoError(f"{mpath}: missing (written by python -m hil demo next to learn/)", 2)
        meta = json.loads(mpath.read_text())
        if Path(meta["teacher"]).resolve() != Path(o.teacher).resolve():
            _say(f"demo: note: the stored parameters were learned from {meta['teacher']}")
        posture, t_store = {k: float(v) for k, v in meta["posture"].items()}, float(meta["t_store"])

    main_walk: Optional[Walk] = None
    if do_walk:
        _say(f"demo: 2/3 walking from standing, a fresh controller with the stored parameters, up to {o.walk_m:g} m "
             f"or {o.walk_s:g} s" + (" (soft start: the teacher blends the robot into the gait, then the CPG alone)"
                                      if o.soft_start else " (the CPG alone from the first tick)"))
        clock.mark("prepare")
        main_walk = walk(o, tch, nv_dir, posture, t_store, o.out / "walk", "walk")
        clock.mark("walk: HIL run")
        for line in main_walk.lines:
            _say("  " + line)
        if o.sim == "simspark":
            _say(f"demo: walk on the server: {server_line(main_walk)}")
        if main_walk.time < main_walk.t_cpg + TICK_S - 1e-9:   # not one tick on the CPG alone
            how = f"fell at {main_walk.time:.2f} s" if main_walk.fell else f"ended at {main_walk.time:.2f} s (--walk-s)"
            raise DemoError(f"the walk {how}, before the stored CPG took over at {main_walk.t_cpg:.2f} s (the soft "
                            f"start's blend-in): nothing was walked on the CPG alone; see {main_walk.out}")
        rec = load_recording(main_walk.out / "run.npz")
        render.snapshot_strip(rec, o.out / "fig5_strip.png", n=8)
        render.path_plot(rec, o.out / "path.png",
                         title=f"walk on the CPG (teacher off from {main_walk.t_cpg:.2f} s)\n{main_walk.line()}")
        rms = walk_fig3(main_walk.out / "bus.log", tch, t_store, main_walk.t_cpg, joints, o.out / "fig3_joints.png")
        if o.heading_reflex is not None:
            from hil.reflex_plot import reflex_plot
            reflex_plot(main_walk.out, o.heading_reflex, o.out / "reflex.png", main_walk.t_cpg)
        lim = actuator_limits(main_walk.out / "run.npz", [j for j in joints if j not in held], main_walk.t_cpg + 1.0)
        report["walk"] = {**_walk_json(main_walk), "rms_pct_vs_teacher": rms, "actuator_limits": lim}
        own = float(np.abs(np.diff(LoopedTeacher(tch).at(np.arange(0.0, 20 * tch.period, TICK_S)), axis=0)).max())
        if o.soft_start:
            _say(f"demo: walk start: the teacher blends the robot from standing into the gait over "
                 f"{teacher_ramp_s(tch):g} s, then at {main_walk.t_cpg:.2f} s the stored CPG takes over (load + "
                 f"free_run) and the teacher is off: target step there {main_walk.first_step:.4f} rad/tick "
                 f"(the teacher's own largest {own:.4f})")
        else:
            _say(f"demo: walk start: first CPG target {main_walk.first_step:.4f} rad from the settled posture")
        clock.mark("walk: figures")
        _say("demo: CPG servo targets vs the teacher (phase of the stored state, bus log): RMS "
             + ", ".join(f"{j} {v:.2f} %" for j, v in rms.items() if v is not None) + " of amplitude"
             + ("; held: " + ", ".join(j for j, v in rms.items() if v is None) if None in rms.values() else ""))
        _say("demo: servos during the walk (the simulator): at the velocity limit / at the torque limit / tracking RMS: "
             + ", ".join(f"{j} {v['at_speed_limit_pct']:.0f} % / "
                         + ("n/a" if v['at_torque_limit_pct'] is None else f"{v['at_torque_limit_pct']:.0f} %")
                         + f" / {v['tracking_rms_rad']:.3f} rad" for j, v in lim.items()))
        _say(f"demo: distance {main_walk.distance:.2f} m, time {main_walk.time:.2f} s, average speed "
             f"{main_walk.speed:.3f} m/s, lateral drift {main_walk.lateral:+.2f} m, heading change "
             f"{main_walk.heading_deg:+.1f} deg, falls {int(main_walk.fell)}"
             + ("" if main_walk.reached else f" (did not reach {o.walk_m:g} m)") + f"; {main_walk.wall_s:.1f} s wall"
             + (f"; on the CPG alone (teacher off, from {main_walk.t_cpg:.2f} s): {main_walk.cpg_part[0]:.2f} m in "
                f"{main_walk.cpg_part[1]:.2f} s ({main_walk.cpg_part[0] / max(main_walk.cpg_part[1], 1e-9):.3f} m/s)"
                if main_walk.t_cpg > 0 else ""))
    rc = 0
    if o.starts > 0:
        from tqdm import tqdm
        min_speed, max_drift = limits(o)
        _say(f"demo: {'3/3 ' if do_walk else ''}acceptance: {o.starts} start conditions (teachers.walk_eval, seed {o.seed}"
             + (f"; on the server each on the lane, heading within +-{SERVER_HEADING_SPAN:g} deg of it, no push"
                if o.sim == "simspark" else "") + f"), each up to "
             f"{o.walk_m:g} m: no fall, |lateral drift| <= {max_drift:g} m, speed >= {min_speed:g} m/s")
        walks = []
        conds = start_conditions(o.starts, o.seed)
        if o.sim == "simspark":
            conds = server_conditions(conds)
        for c in tqdm(conds, desc="acceptance", unit="walk", disable=not (o.progress and sys.stderr.isatty())):
            clock.mark("prepare")
            w = walk(o, tch, nv_dir, posture, t_store, o.out / f"start{c.index}", f"start {c.index}", cond=c, pictures=False)
            clock.mark("acceptance: HIL walks")
            w.summary["start_heading_deg"] = c.heading_deg
            ok, why = w.verdict(o.walk_m)
            walks.append(w)
            _say(f"  start {c.index}: beam heading {c.heading_deg:.1f} deg, leg joint offsets up to "
                 f"{max([abs(v) for v in c.joint_offset.values()] or [0.0]):.3f} rad while settling, push "
                 f"{math.hypot(c.push_n[0], c.push_n[1]):.1f} N x {c.push_s:.2f} s at {c.push_at_s:.2f} s")
            _say(f"  start {c.index}: {w.line()} -> {'PASS' if ok else 'FAIL: ' + '; '.join(why)}")
            if o.sim == "simspark":
                _say(f"  start {c.index}: {server_line(w)}")
            if o.compare_open_loop:
                clock.mark("acceptance: HIL walks")
                r = open_loop(o, tch, c, w.phase0)
                clock.mark("acceptance: open-loop teacher")
                ol = (f"25 m in {r.t_goal:.2f} s ({GOAL_M / r.t_goal:.3f} m/s), lateral drift {r.lateral_at_goal:+.2f} m"
                      if r.t_goal else f"{r.distance:.2f} m in {r.duration:.2f} s")
                how = "open loop" if o.heading_reflex is None else "with the reflex's double model (teachers.heading)"
                _say(f"  start {c.index}: the teacher itself, {how} (no bus, no CPG): {ol}, "
                     f"falls {int(r.fell)}")
                w.summary["open_loop"] = {"t_goal": r.t_goal, "lateral_at_goal": r.lateral_at_goal, "fell": r.fell,
                                          "distance": r.distance, "duration": r.duration}
            if not ok and acceptance_fails:
                rc = 1
        clock.mark("acceptance: HIL walks")
        acceptance_plot(walks, o.out / "acceptance_paths.png", max_drift)
        clock.mark("acceptance: figure")
        passed = sum(w.verdict(o.walk_m)[0] for w in walks)
        best = max(walks, key=lambda w: w.speed if w.reached and not w.fell else 0.0)
        report["acceptance"] = {"starts": [_walk_json(w) for w in walks], "passed": passed,
                                "best_speed": best.speed}
        _say(f"demo: acceptance {passed}/{len(walks)} passed; best speed {best.speed:.3f} m/s ({best.label})")
    clock.mark("prepare")
    report["stage_wall_s"] = clock.stages
    _say("demo: stage times (wall): " + clock.line())
    clock.printed = True
    name = "demo.json" if (do_learn or do_walk) else "acceptance.json"   # acceptance alone keeps demo.json
    with signals.deferred():
        atomic.write_text(o.out / name, json.dumps(report, indent=2, default=str) + "\n")
    _say(f"demo: wrote {o.out}/{name} and the figures in {o.out}")
    if main_walk is not None:
        print(main_walk.line(), flush=True)
    return rc, report


def _walk_json(w: Walk) -> dict[str, Any]:
    ok, why = w.verdict()
    return {"label": w.label, "distance_m": w.distance, "time_s": w.time, "speed_m_s": w.speed, "reached": w.reached,
            "lateral_m": w.lateral, "heading_change_deg": w.heading_deg, "fell": w.fell, "fall_time_s": w.fall_time,
            "first_step_rad": w.first_step, "t_cpg_s": w.t_cpg, "cpg_alone_m": w.cpg_part[0], "cpg_alone_s": w.cpg_part[1], "wall_s": w.wall_s, "pass": ok, "why": why, "line": w.line(),
            "open_loop": w.summary.get("open_loop"), "pose": w.summary.get("pose"),
            "estimate": w.summary.get("estimate"), "estimate_error": w.summary.get("estimate_error"),
            "truth_start": (w.summary.get("truth") or {}).get("start")}


def add_arguments(ap: argparse.ArgumentParser, acceptance: bool = False) -> None:
    ap.add_argument("--teacher", type=Path, default=None,
                    help=f"teacher CSV (default the committed teacher, {default_teacher().relative_to(REPO_ROOT)})")
    ap.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default out/demo)")
    if acceptance:
        ap.add_argument("--nv-dir", type=Path, help="stored parameters (default <out>/learn/nv, from python -m hil demo)")
    else:
        ap.add_argument("--learn-on", choices=("stand", "ground"), default="stand",
                        help="stand (default): the robot hangs on a test stand while it learns (hil/gantry.py); "
                             "ground: the teacher walks the robot open-loop while the controller learns")
        ap.add_argument("--learn-s", type=float, default=150.0,
                        help="limit for the controller to reach free running, simulated s (default 150)")
        ap.add_argument("--after", type=float, default=3.0, help="keep running this long after F = 0, s (default 3)")
        ap.add_argument("--start-phase", type=float, default=0.0,
                        help="store the learned state when the CPG is at this phase of the teacher (0..1), so the "
                             "walk starts from that posture (default 0: the teacher's first sample, where the "
                             "teacher itself starts; some mid-stride postures do not even stand)")
    ap.add_argument("--starts", type=int, default=5 if acceptance else 0,
                    help=f"acceptance walks from this many start conditions (default {5 if acceptance else 0})")
    from teachers import walk_eval
    seed = int(getattr(walk_eval, "HELD_OUT_SEED", 0))
    ap.add_argument("--seed", type=int, default=seed,
                    help=f"seed of the start conditions (default {seed}: teachers.walk_eval's held-out conditions, "
                         "those of the teacher files' open-loop figures)")
    ap.add_argument("--servo-kp", type=float, default=None,
                    help="simulator servo gain, 1/s (default: the teacher's open_loop.servo_kp, else the simulator's)")
    ap.add_argument("--agent-loop", choices=("server", "in-step"), default=None,
                    help="the simulator's servo loop (default: the teacher's; the server's agent loop for a teacher "
                         "tuned in it, the in-step servo for one measured before it existed)")
    ap.add_argument("--no-reflex", action="store_true",
                    help="walk without the firmware's heading reflex even if the teacher names one (open loop)")
    ap.add_argument("--no-open-loop", action="store_true",
                    help="acceptance: do not also play the teacher open loop from each start for comparison")
    ap.add_argument("--no-hold-posture", action="store_true",
                    help="do not teach the teacher's posture metadata as constant columns (the other joints then "
                         "hold the firmware's home posture, 0)")
    ap.add_argument("--hard-start", action="store_true",
                    help="walks start with the loaded CPG at once, from standing in its first posture (default: "
                         "soft start, the teacher blends the robot into the gait and hands over to the CPG)")
    ap.add_argument("--walk-m", type=float, default=GOAL_M, help=f"walk this far, m (default {GOAL_M:g})")
    ap.add_argument("--walk-s", type=float, default=60.0, help="time limit of a walk, simulated s (default 60)")
    ap.add_argument("--settle", type=float, default=1.0, help="settle time before each run, s (default 1)")
    ap.add_argument("--bus", default="auto", help="auto (default), udp, or a SocketCAN interface")
    ap.add_argument("--port", type=int, default=43113, help="UDP port of the host-local bus (default 43113)")
    ap.add_argument("--gif", action="store_true", help="also write walk/run.gif")
    ap.add_argument("--no-progress", action="store_true", help="no progress bars")
    ap.add_argument("--peer-timeout", type=float, default=1.0,
                    help="a run ends with an error when the controller or the simulator is silent this long, s "
                         "(default 1; more on a loaded machine)")
    ap.add_argument("--min-speed", type=float, default=None,
                    help=f"acceptance: slowest passing average speed, m/s (default {MIN_SPEED:g}; --sim simspark "
                         f"{SERVER_MIN_SPEED:g}, issue 12's)")
    ap.add_argument("--max-drift", type=float, default=None,
                    help=f"acceptance: largest passing |lateral drift|, m (default {MAX_DRIFT_M:g}; --sim simspark "
                         f"{SERVER_MAX_DRIFT_M:g})")
    from hil.server_opts import add_server_arguments
    add_server_arguments(ap, connection=True)


def main(args: argparse.Namespace, acceptance: bool = False) -> int:
    from hil import exits
    teacher = args.teacher or default_teacher()
    if not (args.walk_m > 0 and 0 < args.walk_s <= 3600 and args.starts >= 0 and args.settle >= 0):
        print("hil demo: error: --walk-m > 0, --walk-s in (0, 3600], --starts >= 0, --settle >= 0", file=sys.stderr)
        return 2
    if not acceptance and not (0 < args.learn_s <= 3600 and 0 <= args.after <= 60 and 0 <= args.start_phase < 1):
        print("hil demo: error: --learn-s in (0, 3600], --after in [0, 60], --start-phase in [0, 1)", file=sys.stderr)
        return 2
    from teachers.metadata import SERVO_KP_MAX
    if args.servo_kp is not None and not 0 < args.servo_kp < SERVO_KP_MAX:
        print(f"hil demo: error: --servo-kp must be in (0, {SERVO_KP_MAX:g}) 1/s (kp dt < 2 at the 20 ms step), "
              f"got {args.servo_kp:g}", file=sys.stderr)
        return 2
    o = DemoOptions(teacher=teacher, out=args.out, starts=args.starts, seed=args.seed, walk_m=args.walk_m,
                    walk_s=args.walk_s, settle_s=args.settle, bus=args.bus, port=args.port, gif=args.gif,
                    progress=not args.no_progress, hold_posture=not args.no_hold_posture,
                    soft_start=not args.hard_start, servo_kp=args.servo_kp,
                    loop=None if args.agent_loop is None else {"agent_loop": args.agent_loop},
                    # the open-loop comparison runs in our simulator: not what a walk on the server is compared with
                    compare_open_loop=not args.no_open_loop and args.sim == "ode",
                    reflex=not args.no_reflex, sim=args.sim, min_speed=args.min_speed, max_drift=args.max_drift,
                    peer_timeout_s=args.peer_timeout)
    if not 0 < o.peer_timeout_s <= 600:
        print("hil demo: error: --peer-timeout must be in (0, 600] s", file=sys.stderr)
        return 2
    if args.sim == "simspark":
        from hil.server_opts import run_fields
        o.server = {k: v for k, v in run_fields(args).items() if k != "sim"}
    if acceptance:
        o.nv_dir = args.nv_dir
    else:
        o.learn_on, o.learn_s, o.after_s, o.start_phase = args.learn_on, args.learn_s, args.after, args.start_phase
    try:
        with signals.armed():   # between the runs too (plots, comparisons); the runs defer their clean-up
            rc, _ = run_demo(o, do_learn=not acceptance, do_walk=not acceptance, acceptance_fails=acceptance)
    except KeyboardInterrupt as e:   # Ctrl-C, SIGTERM, SIGHUP (hil/signals.py)
        signum = signals.signum_of(e)
        print(f"hil demo: interrupted by {signals.signal_name(signum)}; the runs so far left their outputs in "
              f"{o.out} (an interrupted run: firmware.log, bus.log.failed, summary.json); no {'acceptance' if acceptance else 'demo'}.json",
              file=sys.stderr)
        return signals.exit_status(signum)
    except DemoError as e:   # a stage that ran and failed (1), or refused its input (2)
        print(f"hil demo: error: {e}", file=sys.stderr)
        return e.code
    except exits.setup_errors() as e:   # the teacher file, the firmware, the bus: hil/exits.py's rule
        return exits.refuse("hil demo", e)
    return rc
