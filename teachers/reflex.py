"""A prototype of the smallest sensory feedback that keeps an open-loop teacher walk straight: a
heading reflex from the IMU gyro onto the step length. Evaluation only (Python, in the simulator);
it is the proposal for the firmware, not firmware.

    python -m teachers.reflex teachers/walk6.csv --gain 1.0 --seconds 30 --starts 5

The reflex integrates the torso gyro's yaw rate (the IMU's z axis, torso frame; no ground truth)
into a heading estimate psi (rad, counter-clockwise +) and scales the swing of the hip pitch
joints per leg, around each joint's mean over a period:

    u = clip(gain * psi, -u_max, u_max)
    l<hip>(t) = m + (1 + u) (teacher_l(t) - m),    r<hip>(t) = m + (1 - u) (teacher_r(t) - m)

A left turn (psi > 0) lengthens the left step and shortens the right one, which turns the robot
back to the right. In the firmware this is one multiply per hip joint on the pattern layer's
oscillating part (the offset is the readout's 0th weight) and one integrator of the gyro: a few
multiply-accumulates a tick, no new state beyond psi.
"""
from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

import numpy as np

from teachers.walk_eval import (GOAL_DISTANCE_M, StartCondition, Summary, WalkResult,
                                start_conditions, start_walk, teacher_targets)

HIP_JOINTS = ("llj3", "rlj3")


def play_with_reflex(world, teacher, seconds: float, cond: StartCondition, gain: float,  # noqa: ANN001
                     u_max: float = 0.3, ramp_s: float = 0.5, actuator: str = "step") -> WalkResult:
    from sim.rollout import outcome
    names, dt, n, q, a = start_walk(world, teacher_targets(teacher, world.joint_names), seconds, cond, ramp_s)
    il, ir = names.index("llj3"), names.index("rlj3")
    yl, yr = names.index("llj1"), names.index("rlj1")
    base_yl, base_yr = q[:, yl].copy(), q[:, yr].copy()
    mean = {j: float(np.mean(teacher.column(j)[:int(round(teacher.period / teacher.dt))])) for j in HIP_JOINTS}
    push_step = int(round(cond.push_at_s / dt)) if cond.push_s > 0 else -1
    psi = 0.0
    t_goal = lat_goal = None
    max_lat = 0.0
    for k in range(n):
        if k == push_step:
            world.push(cond.push_n, cond.push_s)
        u = float(np.clip(gain * psi, -u_max, u_max)) * float(a[k, 0])
        row = q[k].copy()
        if actuator == "step":
            row[il] = mean["llj3"] + (1.0 + u) * (row[il] - mean["llj3"])
            row[ir] = mean["rlj3"] + (1.0 - u) * (row[ir] - mean["rlj3"])
        else:
            # hip yaw-pitch: only negative angles exist (limit +1 deg); a negative llj1 turns the
            # left foot's toes to the left (and flexes the hip a little), rlj1 the right's to the
            # right. Turned left (psi > 0): toe the right foot out, and vice versa.
            row[yr] = base_yr[k] - max(u, 0.0)
            row[yl] = base_yl[k] - max(-u, 0.0)
        world.step(1, targets=row[None, :], stop_on_fall=True)
        psi += float(world.sensors().gyro[2]) * dt
        if k % 5 == 4 or world.fallen:
            r = outcome(world)
            max_lat = max(max_lat, abs(r.lateral))
            if t_goal is None and r.distance >= GOAL_DISTANCE_M:
                t_goal, lat_goal = world.time, r.lateral
        if world.fallen:
            break
    r = outcome(world)
    return WalkResult(seconds, r.duration, r.distance, r.lateral, r.heading_change_deg, r.fell, r.fall_time,
                      t_goal, lat_goal, max_lat)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m teachers.reflex", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("file", help="teacher CSV")
    ap.add_argument("--gain", type=float, default=1.0, help="step-length change per rad of heading (default 1)")
    ap.add_argument("--u-max", type=float, default=0.3, help="largest correction: step-length fraction or yaw rad (default 0.3)")
    ap.add_argument("--actuator", choices=("step", "yaw"), default="step",
                    help="step: hip pitch step length per leg; yaw: hip yaw-pitch lj1 toe-out of one foot")
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--starts", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0, help="seed of the start conditions")
    ap.add_argument("--no-progress", action="store_true")
    a = ap.parse_args(argv)
    from tqdm import tqdm

    from sim.world import World
    from teachers.teacher_file import TeacherFileError, read_teacher
    try:
        tch = read_teacher(a.file)
    except TeacherFileError as e:
        print(str(e), file=sys.stderr)
        return 1
    if not all(j in tch.joints for j in HIP_JOINTS):
        print(f"{a.file}: the reflex needs the hip pitch columns {', '.join(HIP_JOINTS)}", file=sys.stderr)
        return 1
    w = World()
    ramp = float(json.loads(tch.metadata.get("open_loop", "{}")).get("ramp_s", 0.5))
    runs = []
    for c in tqdm(start_conditions(a.starts, a.seed), desc=f"reflex gain {a.gain:g}", unit="walk", disable=a.no_progress):
        runs.append(play_with_reflex(w, tch, a.seconds, c, a.gain, a.u_max, ramp, a.actuator))
        print(f"  {c.describe()} -> {runs[-1].line()}")
    s = Summary(runs)
    print(f"reflex: {a.file}: {a.actuator} gain {a.gain:g}: falls {s.falls}/{len(runs)}; " + json.dumps(s.as_meta(), sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
