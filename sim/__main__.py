"""python -m sim: the simulated NAO (ODE, RoboCup 3D server physics) from the command line.

  python -m sim stand --seconds 10 --out out/sim/stand
  python -m sim replay build/teachers/synthetic_walk6.csv --seconds 10 --out out/sim/replay

Prints the outcome (distance along the start heading, lateral drift, heading change, fell or not)
and writes the recording (run.npz), a snapshot strip (strip.png), the torso path seen from above
(path.png) and an animation (run.gif) into --out. A run stops when the robot falls and says when;
the outcome is then the one at the fall.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sim import render
from sim._build import OdeConfigError, ode_configuration
from sim.model import DEFAULT_MODEL, ModelError
from sim.options import AGENT_LOOPS, LCP_SOLVERS, SOLVERS, WorldOptions
from sim.record import Recorder, load_recording
from sim.rollout import outcome
from sim.trajectory import TrajectoryError, ramp_amplitude, read_trajectory
from sim.world import SimulationError, World


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m sim", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--seconds", type=float, default=10.0, help="simulated time (default 10)")
    common.add_argument("--out", type=Path, default=Path("out/sim"), help="folder for the pictures and run.npz")
    common.add_argument("--x", type=float, default=0.0, help="start torso x, m (default 0)")
    common.add_argument("--y", type=float, default=0.0, help="start torso y, m (default 0)")
    common.add_argument("--heading", type=float, default=0.0,
                        help="start heading, deg counter-clockwise from world +x (default 0)")
    common.add_argument("--settle", type=float, default=0.0, help="settle this long after the beam first, s")
    common.add_argument("--dt", type=float, default=WorldOptions.dt, help=f"physics step, s (default {WorldOptions.dt:g}, the tick and the server's cycle)")
    common.add_argument("--solver", choices=SOLVERS, default="step", help="ODE solver (default step = dWorldStep)")
    common.add_argument("--lcp", choices=LCP_SOLVERS[:2], default=WorldOptions.lcp,
                        help="how dWorldStep's LCP is solved: tree (default; the same solution, several times "
                             "faster; needs the project's ODE build) or dantzig (ODE's own, rcssserver3d's)")
    common.add_argument("--kp", type=float, default=WorldOptions.servo_kp, help="servo gain, 1/s")
    common.add_argument("--agent-loop", choices=AGENT_LOOPS[:2], default=WorldOptions.agent_loop,
                        help="servo loop: the server's agent loop (default: two-cycle delay, printed angles) or in-step")
    common.add_argument("--model", type=Path, default=DEFAULT_MODEL, help="robot model file")
    common.add_argument("--snapshots", type=int, default=8, help="pictures in the strip (default 8)")
    common.add_argument("--no-pictures", action="store_true", help="only print the outcome and write run.npz")
    sub.add_parser("stand", parents=[common], help="stand with every servo target at 0",
                   description="Beam the robot and hold every joint at 0.")
    rp = sub.add_parser("replay", parents=[common], help="play a joint-trajectory CSV open-loop",
                        description="Play a trajectory file (t,<joint names...>, rad; teachers/README.md; the "
                                    "time column may also be named time or time_s) open-loop through the servos; "
                                    "joints not in the file hold 0. The robot starts from the file's posture "
                                    "(each joint's mean) and the swing around it grows over --ramp.")
    rp.add_argument("file", type=Path, help="trajectory CSV")
    rp.add_argument("--once", action="store_true", help="play the file once and then hold its last sample "
                                                        "(default: loop it)")
    rp.add_argument("--ramp", type=float, default=0.5,
                    help="grow the amplitude around each joint's offset from 0 to full over this many s "
                         "(default 0.5; 0: the file as it is from the first step)")
    return ap


def main(argv: list[str] | None = None) -> int:
    a = _parser().parse_args(argv)
    try:
        opts = WorldOptions(dt=a.dt, solver=a.solver, lcp=a.lcp, servo_kp=a.kp, agent_loop=a.agent_loop)
        world = World(opts, model=a.model)
        traj = read_trajectory(a.file, world.joint_names) if a.cmd == "replay" else None
    except (ModelError, TrajectoryError, ValueError, OdeConfigError) as e:
        print(f"sim: {e}", file=sys.stderr)
        return 2
    if a.seconds <= 0 or a.snapshots < 1:
        print("sim: --seconds and --snapshots must be > 0", file=sys.stderr)
        return 2
    if a.cmd == "replay" and not (0 <= a.ramp <= a.seconds):
        print(f"sim: --ramp must be in [0, --seconds], got {a.ramp:g}", file=sys.stderr)
        return 2
    n = int(round(a.seconds / opts.dt))
    times = (np.arange(n) + 1) * opts.dt
    targets = None
    posture = None
    if traj is not None:
        posture = traj.offset_targets(world.joint_names)
        targets = traj.targets(world.joint_names, times, loop=not a.once)
        targets = ramp_amplitude(targets, posture, times, a.ramp)
    world.reset(x=a.x, y=a.y, heading_deg=a.heading, settle_s=a.settle, targets=posture)
    rec = Recorder()
    world.record(rec)
    print(f"sim: {ode_configuration().split()[-1]}, {opts.solver} at {opts.dt} s (LCP: {world.lcp}), model {a.model.name}, "
          f"{opts.agent_loop} servo loop at kp {opts.servo_kp:g}, "
          f"{a.cmd} {a.file if traj is not None else ''}".rstrip())
    wall = time.perf_counter()
    chunk = max(1, int(round(1.0 / opts.dt)))
    try:
        with tqdm(total=n, unit="step", desc=a.cmd, leave=False, disable=not sys.stderr.isatty()) as bar:
            k = 0
            while k < n:
                m = min(chunk, n - k)
                done = world.step(m, targets=None if targets is None else targets[k:k + m], stop_on_fall=True)
                k += done
                bar.update(done)
                if done < m:
                    break
    except SimulationError as e:
        print(f"sim: {e}", file=sys.stderr)
        return 1
    wall = time.perf_counter() - wall
    world.record(None)
    r = outcome(world)
    print(f"{a.cmd}: {r.line()}")
    if r.fell:
        print(f"sim: the robot fell at {r.fall_time:.2f} s; stopped there (the outcome above is at the fall)")
    print(f"sim: {k} steps in {wall:.2f} s wall = {k * opts.dt / wall:.1f}x real time")
    a.out.mkdir(parents=True, exist_ok=True)
    npz = rec.save(a.out / "run.npz")
    written = [npz]
    if not a.no_pictures:
        recording = load_recording(npz)
        title = f"{a.cmd}: {r.distance:+.2f} m, drift {r.lateral:+.2f} m, fell: {'yes' if r.fell else 'no'}"
        written.append(render.snapshot_strip(recording, a.out / "strip.png", n=a.snapshots))
        written.append(render.path_plot(recording, a.out / "path.png", title=title))
        written.append(render.animation(recording, a.out / "run.gif"))
    for p in written:
        print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
