"""Play a gait or a teacher file open-loop in the simulator from perturbed start conditions, and
measure the walk: distance, speed, lateral drift, heading change, falls, time to 25 m.

    python -m teachers.walk_eval teachers/walk6.csv --seconds 30 --starts 5

Open-loop walking is chaotic: bit-level differences (a different beam heading changes the
rounding of every step) grow into different paths within seconds, so one run says little. A
*start condition* is therefore a small, reproducible perturbation of the start, drawn from a
seeded generator (condition 0 is the nominal start):

- the beam heading (the world is rotation-invariant, the rounding is not: a different "seed");
- the start phase of the gait (a fraction of a period);
- a slight initial joint offset: the robot settles for 0.3 s on leg targets offset by up to
  +-0.03 rad before the gait blends in from that pose;
- a push on the torso (5-8 N for 0.1 s, any horizontal direction, between 1 and 3 s).

The walk runs in the simulator's servo loop the file was measured in (`loop_of`: its open_loop
metadata names agent_loop, servo_kp, servo_predict; by default the server's agent loop, in which a
target shows two cycles later, as on rcssserver3d). The gait blends in from the start pose over
`ramp_s` (smoothstep), then plays as it is; with a
heading reflex (teachers.heading: the controller's one piece of feedback, the IMU yaw rate onto
the hip yaw-pitch joints) the walk is stepped tick by tick as the firmware does it. All figures are
in the frame of the robot's start pose (forward distance, lateral to the left, heading change
counter-clockwise), like sim.rollout.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np
import numpy.typing as npt

from teachers import metadata
from teachers.heading import HeadingParams, HeadingReflex, quantize_gyro

LEG_JOINTS = tuple(f"{s}lj{k}" for s in "rl" for k in range(1, 7))
GOAL_DISTANCE_M = 25.0
CHUNK_STEPS = 5   # progress is sampled every 5 steps (0.1 s) for the 25 m crossing
# Seed of the held-out start conditions of the open-loop figures a teacher file carries (the
# search draws its own, per generation, from its --seed).
HELD_OUT_SEED = 20261214
DEFAULT_RAMP_S = 0.5

TargetFn = Callable[[npt.NDArray[np.float64], float], npt.NDArray[np.float64]]   # (times, phase0) -> (n, 22)
# the servo loop, as sim.options.WorldOptions names it, and the LCP solver the figures came from
LOOP_KEYS = ("agent_loop", "servo_kp", "servo_predict", "lcp")


def loop_of(open_loop: Mapping[str, object] | None) -> dict[str, object]:
    """The simulator's servo loop a teacher's figures were measured in, from its `open_loop`
    metadata, as sim.options.WorldOptions keywords ({} = the simulator's defaults: the server's
    agent loop). Files measured before the server loop existed name no `agent_loop`: they were
    measured with the in-step servo, so that is what they get; files measured before the tree LCP
    solver name no `lcp`: ODE's Dantzig solver computed their figures, and only it replays them
    step for step (a 30 s walk is chaotic: the same physics with other rounding ends elsewhere)."""
    if not open_loop:
        return {}
    out: dict[str, object] = {"agent_loop": str(open_loop.get("agent_loop", "in-step")),
                              "lcp": str(open_loop.get("lcp", "dantzig"))}
    if open_loop.get("servo_kp") is not None:
        out["servo_kp"] = float(open_loop["servo_kp"])  # type: ignore[arg-type]
    if open_loop.get("servo_predict") is not None:
        out["servo_predict"] = bool(open_loop["servo_predict"])
    return out


def loop_record(loop: Mapping[str, object] | None) -> dict[str, object]:
    """The servo loop written out in full (every LOOP_KEYS entry, defaults filled in): what a
    teacher file's open_loop metadata records, so that it says which loop its figures are from."""
    from sim.options import WorldOptions
    o = WorldOptions(**dict(loop or {}))  # type: ignore[arg-type]
    return {k: getattr(o, k) for k in LOOP_KEYS}


@dataclass(frozen=True)
class StartCondition:
    index: int = 0
    heading_deg: float = 0.0
    phase0: float = 0.0                                     # periods
    joint_offset: dict[str, float] = field(default_factory=dict)   # rad, leg joints, held while settling
    settle_s: float = 0.0
    push_n: tuple[float, float, float] = (0.0, 0.0, 0.0)    # world frame, N
    push_at_s: float = 0.0
    push_s: float = 0.0

    def describe(self) -> str:
        p = math.hypot(self.push_n[0], self.push_n[1])
        return (f"start {self.index}: heading {self.heading_deg:.1f} deg, phase {self.phase0:.3f}, "
                f"offset max {max([abs(v) for v in self.joint_offset.values()] or [0.0]):.3f} rad, "
                f"push {p:.1f} N x {self.push_s:.2f} s at {self.push_at_s:.2f} s")


def start_conditions(n: int, seed: int = 0) -> list[StartCondition]:
    """n start conditions: 0 the nominal start, the others drawn from `seed` (same seed, same list)."""
    out = [StartCondition()]
    rng = np.random.default_rng(seed)
    for i in range(1, n):
        heading = float(rng.uniform(0.0, 360.0))
        phase = float(rng.uniform(0.0, 1.0))
        offs = {j: float(rng.uniform(-0.03, 0.03)) for j in LEG_JOINTS}
        ang = float(rng.uniform(0.0, 2 * math.pi))
        mag = float(rng.uniform(5.0, 8.0))
        at = float(rng.uniform(1.0, 3.0))
        out.append(StartCondition(i, heading, phase, offs, 0.3, (mag * math.cos(ang), mag * math.sin(ang), 0.0), at, 0.1))
    return out


@dataclass(frozen=True)
class WalkResult:
    seconds: float              # asked
    duration: float             # simulated (shorter after a fall)
    distance: float             # m, forward along the start heading
    lateral: float              # m, left +, at the end
    heading_change_deg: float
    fell: bool
    fall_time: float | None
    t_goal: float | None        # s when the distance first reached GOAL_DISTANCE_M (None: not reached)
    lateral_at_goal: float | None
    max_abs_lateral: float

    @property
    def speed(self) -> float:
        """Average forward speed over the whole asked time (m/s; a fall counts as standing still)."""
        return self.distance / self.seconds

    def line(self) -> str:
        goal = (f", 25 m in {self.t_goal:.2f} s ({GOAL_DISTANCE_M / self.t_goal:.3f} m/s, lateral {self.lateral_at_goal:+.2f} m)"
                if self.t_goal else "")
        fell = f"yes at {self.fall_time:.2f} s" if self.fell and self.fall_time is not None else "no"
        return (f"{self.duration:.1f} s: distance {self.distance:+.2f} m ({self.distance / max(self.duration, 1e-9):.3f} m/s), "
                f"lateral {self.lateral:+.2f} m, heading {self.heading_change_deg:+.1f} deg, fell: {fell}{goal}")


def _smoothstep(x: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def start_walk(world, targets_fn: TargetFn, seconds: float, cond: StartCondition,  # noqa: ANN001
               ramp_s: float) -> tuple[list[str], float, int, np.ndarray, np.ndarray]:
    """Reset `world` for `cond` and return (joint names, dt, steps, targets (steps x joints), blend
    weight (steps x 1)): the gait blended in from the start pose over `ramp_s`."""
    names = world.joint_names
    dt = world.options.dt
    n = int(round(seconds / dt))
    start_pose = np.zeros(len(names))
    for j, v in cond.joint_offset.items():
        start_pose[names.index(j)] = v
    world.reset(heading_deg=cond.heading_deg, settle_s=cond.settle_s,
                targets=start_pose if cond.settle_s > 0 else None)
    times = (np.arange(n) + 1) * dt
    q = targets_fn(times, cond.phase0)
    a = _smoothstep(times / ramp_s)[:, None] if ramp_s > 0 else np.ones((n, 1))
    return names, dt, n, (1.0 - a) * start_pose[None, :] + a * q, a


def play(world, targets_fn: TargetFn, seconds: float, cond: StartCondition = StartCondition(),  # noqa: ANN001
         ramp_s: float = 0.5, reflex: HeadingParams | None = None) -> WalkResult:
    """Reset `world` (a sim.world.World) for `cond`, blend the gait in and play it for `seconds`;
    with `reflex`, the heading reflex runs from the first step (as the firmware's does from the
    walk's first tick: the gyro as the bus carries it, after the previous step)."""
    from sim.rollout import outcome
    names, dt, n, q, _ = start_walk(world, targets_fn, seconds, cond, ramp_s)
    hdg = HeadingReflex(reflex, dt) if reflex is not None else None
    ir, il = names.index("rlj1"), names.index("llj1")
    push_step = int(round(cond.push_at_s / dt)) if cond.push_s > 0 else -1
    t_goal = lat_goal = None
    max_lat = 0.0
    done = 0
    while done < n:
        if done == push_step:
            world.push(cond.push_n, cond.push_s)
        k = min(CHUNK_STEPS, n - done)
        if done < push_step < done + k:
            k = push_step - done      # stop exactly at the push step
        if hdg is None:
            got = world.step(k, targets=q[done:done + k], stop_on_fall=True)
        else:
            rows = q[done:done + k].copy()
            got = 0
            for i in range(k):
                dr, dl = hdg.offsets(hdg.tick(quantize_gyro(float(world.sensors().gyro[2]))))
                rows[i, ir] += dr
                rows[i, il] += dl
                got += world.step(1, targets=rows[i:i + 1], stop_on_fall=True)
                if world.fallen:
                    break
        done += got
        r = outcome(world)
        max_lat = max(max_lat, abs(r.lateral))
        if t_goal is None and r.distance >= GOAL_DISTANCE_M:
            t_goal, lat_goal = world.time, r.lateral
        if got < k or world.fallen:
            break
    r = outcome(world)
    return WalkResult(seconds, r.duration, r.distance, r.lateral, r.heading_change_deg, r.fell, r.fall_time,
                      t_goal, lat_goal, max_lat)


# ------------------------------------------------------------------------------ target functions
def gait_targets(gait, joint_names: Sequence[str]) -> TargetFn:  # noqa: ANN001 - teachers.gait.Gait
    return lambda t, phase0: gait.targets(joint_names, t, phase0)


def teacher_targets(teacher, joint_names: Sequence[str]) -> TargetFn:  # noqa: ANN001 - Teacher
    """Targets from a teacher file: its columns looped (teachers.playback), the `posture` metadata
    (JSON {joint: rad}) on the other joints, 0 where neither says anything."""
    from teachers.playback import LoopedTeacher
    looped = LoopedTeacher(teacher)
    posture = metadata.posture(teacher)
    cols = [teacher.joints.index(n) if n in teacher.joints else -1 for n in joint_names]

    def fn(t: npt.NDArray[np.float64], phase0: float) -> npt.NDArray[np.float64]:
        s = looped.at(t + phase0 * teacher.period)
        out = np.empty((t.size, len(joint_names)))
        for i, (name, c) in enumerate(zip(joint_names, cols)):
            out[:, i] = s[:, c] if c >= 0 else float(posture.get(name, 0.0))
        return out
    return fn


@dataclass(frozen=True)
class Summary:
    runs: list[WalkResult]

    @property
    def falls(self) -> int:
        return sum(r.fell for r in self.runs)

    def as_meta(self) -> dict[str, object]:
        """The open-loop figures a teacher file carries."""
        ok = [r for r in self.runs if not r.fell]
        def rng(vals: list[float], nd: int) -> list[float]:
            return [round(min(vals), nd), round(max(vals), nd)] if vals else []
        return {"seconds": self.runs[0].seconds, "starts": len(self.runs), "falls": self.falls,
                "speed_m_s": rng([r.speed for r in self.runs], 3),
                "lateral_m": rng([r.lateral for r in self.runs], 2),
                "heading_deg": rng([r.heading_change_deg for r in self.runs], 1),
                "t_25m_s": rng([r.t_goal for r in ok if r.t_goal is not None], 2),
                "reached_25m": sum(1 for r in ok if r.t_goal is not None),
                "lateral_at_25m_m": rng([r.lateral_at_goal for r in ok if r.lateral_at_goal is not None], 2)}


def evaluate(targets_fn_factory: Callable[[Sequence[str]], TargetFn], seconds: float, starts: int, seed: int,
             ramp_s: float = 0.5, progress: bool = True, loop: Mapping[str, object] | None = None,
             reflex: HeadingParams | None = None) -> Summary:
    """loop: the servo loop (WorldOptions keywords, LOOP_KEYS; None = the simulator's defaults)."""
    from tqdm import tqdm

    from sim.options import WorldOptions
    from sim.world import World
    w = World(WorldOptions(**dict(loop or {})))  # type: ignore[arg-type]
    fn = targets_fn_factory(w.joint_names)
    runs = []
    for c in tqdm(start_conditions(starts, seed), desc="open-loop walks", unit="walk", disable=not progress):
        runs.append(play(w, fn, seconds, c, ramp_s, reflex))
    return Summary(runs)


def measure_params(gait, meta: dict[str, object], seconds: float = 30.0, starts: int = 5,  # noqa: ANN001 - Gait
                   seed: int = HELD_OUT_SEED, ramp_s: float = DEFAULT_RAMP_S, progress: bool = True,
                   loop: Mapping[str, object] | None = None, reflex: HeadingParams | None = None) -> tuple[dict[str, object], Summary]:
    """The open-loop figures of the teacher file that `gait` + `meta` make: its rows are played
    (not the analytic gait), so the figures are those of the committed CSV."""
    from teachers.gait import teacher_from_params
    from teachers.teacher_file import format_teacher, parse_teacher
    # through the file's text: the rows played are the 9-decimal values the CSV holds, bit for bit
    tch = parse_teacher(format_teacher(teacher_from_params(gait, meta)))
    s = evaluate(lambda names: teacher_targets(tch, names), seconds, starts, seed, ramp_s, progress, loop, reflex)
    extra: dict[str, object] = loop_record(loop)
    if reflex is not None:
        extra["heading_reflex"] = reflex.to_json()
    return {**s.as_meta(), "ramp_s": ramp_s, "conditions_seed": seed, **extra}, s


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m teachers.walk_eval", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("file", help="teacher CSV, or gait parameter JSON (teachers.search output)")
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--starts", type=int, default=5, help="start conditions (0 = nominal)")
    ap.add_argument("--seed", type=int, default=HELD_OUT_SEED,
                    help=f"seed of the start conditions (default {HELD_OUT_SEED}, the held-out ones of the teacher files)")
    ap.add_argument("--ramp", type=float, default=None,
                    help=f"blend-in time, s (default: the file's open_loop.ramp_s, else {DEFAULT_RAMP_S})")
    ap.add_argument("--servo-kp", type=float, default=None,
                    help="servo gain of the simulator, 1/s (default: the file's open_loop.servo_kp, else the simulator's)")
    ap.add_argument("--agent-loop", choices=("server", "in-step"), default=None,
                    help="the simulator's servo loop (default: the file's open_loop.agent_loop; files that name none "
                         "were measured in-step; no open_loop at all: the server's)")
    ap.add_argument("--heading-reflex", metavar="GAIN,GAIN_I,U_MAX[,GAIN_Y]",
                    help="walk with this heading reflex (default: the file's heading_reflex metadata, if any)")
    ap.add_argument("--no-reflex", action="store_true", help="walk open loop even if the file has a heading reflex")
    ap.add_argument("--json", action="store_true", help="print the summary as JSON too")
    ap.add_argument("--update", action="store_true",
                    help="(gait parameter JSON only) measure the teacher file it makes and store the figures "
                         "as its open_loop / falls metadata (then regenerate the CSV with teachers.gait)")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    if not (a.seconds > 0 and a.starts >= 1):
        print("walk_eval: --seconds must be > 0 and --starts >= 1", file=sys.stderr)
        return 2
    if a.servo_kp is not None and not 0 < a.servo_kp < metadata.SERVO_KP_MAX:
        print(f"walk_eval: --servo-kp must be in (0, {metadata.SERVO_KP_MAX:g}) 1/s (kp dt < 2 at the 20 ms step), "
              f"got {a.servo_kp:g}", file=sys.stderr)
        return 2
    try:
        if a.file.endswith(".json"):
            from teachers.gait import load_params
            gait, meta = load_params(a.file)
            metadata.check_objects(meta, a.file)
            recorded = dict(meta.get("open_loop") or {})  # type: ignore[call-overload]
            hr = meta.get("heading_reflex")
            stored = HeadingParams.from_json(hr, f"{a.file}: heading_reflex") if hr is not None else None
            factory = lambda names: gait_targets(gait, names)  # noqa: E731
        else:
            from teachers.teacher_file import read_teacher
            tch = read_teacher(a.file)
            recorded = metadata.open_loop_figures(tch)
            stored = metadata.heading_reflex(tch)
            factory = lambda names: teacher_targets(tch, names)  # noqa: E731
        reflex = HeadingParams.parse(a.heading_reflex) if a.heading_reflex else (None if a.no_reflex else stored)
    except (ValueError, json.JSONDecodeError) as e:   # GaitError, TeacherFileError, HeadingError: one line
        print(str(e), file=sys.stderr)
        return 1
    # by default the file is played as its figures were measured (blend-in time, servo gain)
    ramp = a.ramp if a.ramp is not None else float(recorded.get("ramp_s", DEFAULT_RAMP_S))
    loop = loop_of(recorded)
    if a.agent_loop is not None:
        loop = {"agent_loop": a.agent_loop}      # another loop: the file's gain belongs to its own
    if a.servo_kp is not None:
        loop["servo_kp"] = a.servo_kp
    try:
        from sim.options import WorldOptions
        WorldOptions(**loop)  # type: ignore[arg-type]
    except ValueError as e:
        print(f"walk_eval: {e}", file=sys.stderr)
        return 2
    if a.update:
        if not a.file.endswith(".json"):
            print("walk_eval: --update needs a gait parameter JSON file", file=sys.stderr)
            return 2
        from teachers.gait import save_params
        ol, s = measure_params(gait, meta, a.seconds, a.starts, a.seed, float(ramp), not a.no_progress, loop, reflex)
        meta = {**meta, "open_loop": ol, "falls": f"{s.falls}/{len(s.runs)}"}
        for c, r in zip(start_conditions(a.starts, a.seed), s.runs):
            print(f"{c.describe()}\n  -> {r.line()}")
        save_params(a.file, gait, meta)
        print(f"walk_eval: {a.file}: updated open_loop: " + json.dumps(ol, sort_keys=True))
        return 0
    s = evaluate(factory, a.seconds, a.starts, a.seed, float(ramp), progress=not a.no_progress, loop=loop,
                 reflex=reflex)
    print("walk_eval: servo loop " + ", ".join(f"{k} {v}" for k, v in loop_record(loop).items()))
    if reflex is not None:
        print(f"walk_eval: heading reflex {reflex.option()} (gain, gain_i, u_max)")
    for c, r in zip(start_conditions(a.starts, a.seed), s.runs):
        print(f"{c.describe()}\n  -> {r.line()}")
    print(f"walk_eval: {a.file}: falls {s.falls}/{len(s.runs)}; " + json.dumps(s.as_meta(), sort_keys=True))
    if a.json:
        print(json.dumps([asdict(r) for r in s.runs]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
