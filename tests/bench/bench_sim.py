"""Simulator speed: real-time factor of the 22-joint NAO at the default step (dWorldStep, 0.02 s)
standing and with every leg joint moving sinusoidally, µs per step, and one 10 s rollout.
Wall-clock, one core, best of a few repeats (other processes share the machine)."""
from __future__ import annotations

import time

import numpy as np

from sim.record import Recorder
from sim.rollout import rollout
from sim.world import World
from tests.bench.common import report

SECONDS = 10.0
REPEATS = 3


def gait_targets(w: World, n: int, freq_hz: float = 2.0) -> np.ndarray:
    """All 12 leg joints moving sinusoidally, in a pattern the robot survives (the benchmark must
    time a robot on its feet, not one lying still): a squat (hip, knee, ankle pitch, torso kept
    upright) plus a small sway (hip and ankle roll, feet kept flat) and hip yaw-pitch wobble."""
    t = (np.arange(n) + 1) * w.options.dt
    squat = 0.25 * (1 - np.cos(2 * np.pi * freq_hz * t))       # 0 .. 0.5 rad
    sway = 0.04 * np.sin(2 * np.pi * freq_hz / 2 * t)
    wobble = 0.03 * np.sin(2 * np.pi * freq_hz * t)
    shape = {"lj1": -wobble - 0.03, "lj2": sway, "lj3": squat, "lj4": -2 * squat, "lj5": squat, "lj6": -sway}
    targets = np.zeros((n, w.n_joints))
    for i, name in enumerate(w.joint_names):
        if name[1:3] == "lj":
            targets[:, i] = shape[name[1:]]
    return targets


CPU: dict[str, float] = {}


def _best_wall(w: World, n: int, targets: np.ndarray | None, record: bool = False, tag: str = "") -> float:
    """Best wall time of REPEATS runs (and the best process CPU time, kept in CPU[tag]: on a
    shared machine it shows what the step costs when other processes take the cores)."""
    best, best_cpu = float("inf"), float("inf")
    for _ in range(REPEATS):
        w.reset()
        w.record(Recorder() if record else None)
        t0, c0 = time.perf_counter(), time.process_time()
        w.step(n, targets=targets)
        best = min(best, time.perf_counter() - t0)
        best_cpu = min(best_cpu, time.process_time() - c0)
        if w.fallen:
            raise RuntimeError("bench_sim: the robot fell; the figure would time a robot lying still")
    CPU[tag] = best_cpu
    return best


def main() -> int:
    w = World()
    n = int(round(SECONDS / w.options.dt))
    stand = _best_wall(w, n, None, tag="stand")
    targets = gait_targets(w, n)
    gait = _best_wall(w, n, targets, tag="gait")
    report("sim_rtf_stand", SECONDS / stand, "x")
    report("sim_rtf_gait", SECONDS / gait, "x")
    report("sim_us_per_step", 1e6 * gait / n, "us")
    report("sim_us_per_step_cpu", 1e6 * CPU["gait"] / n, "us")
    # recording on/off interleaved, best of each: the least noisy wall-clock comparison
    # (process CPU time: preemption by other processes does not count)
    plain, recorded = float("inf"), float("inf")
    for _ in range(REPEATS):
        _best_wall(w, n, targets, record=False, tag="plain")
        plain = min(plain, CPU["plain"])
        _best_wall(w, n, targets, record=True, tag="rec")
        recorded = min(recorded, CPU["rec"])
    w.record(None)
    report("sim_record_overhead", 100.0 * (recorded - plain) / plain, "%")
    best = float("inf")
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        r = rollout(targets, SECONDS, world=w)
        if r.fell:
            print("bench_sim: the rollout fell")
            return 1
        best = min(best, time.perf_counter() - t0)
    report("sim_rollout_10s", 1e3 * best, "ms")
    # the search's view: 10 s walking rollouts (the example gait) through a pool of 2 processes
    from pathlib import Path

    from sim.rollout import RolloutPool
    from sim.trajectory import read_trajectory
    tr = read_trajectory(Path(__file__).resolve().parents[2] / "sim" / "examples" / "example_walk6.csv", w.joint_names)
    times = (np.arange(n) + 1) * w.options.dt
    walk = tr.targets(w.joint_names, times) * np.clip(times / 0.5, 0, 1)[:, None]
    batch = [walk * (1 + 1e-3 * k) for k in range(8)]
    with RolloutPool(workers=2, seconds=SECONDS) as pool:
        pool.map(batch[:2], timeout=300)                 # start-up (spawn, build the worlds)
        t0 = time.perf_counter()
        res = pool.map(batch, timeout=300)
        wall = time.perf_counter() - t0
    report("sim_walk_rollouts_per_s_pool2", len(batch) / wall, "1/s")
    report("sim_rtf_walk_pool2", sum(r.duration for r in res) / wall, "x")
    _instructions()
    return 0


def _instructions(steps: int = 100) -> None:
    """Instructions per step of the gait case under callgrind (counted inside sim_step only), with
    and without recording: figures that do not depend on what else runs on the machine."""
    import os
    import re
    import shutil
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    if shutil.which("valgrind") is None:
        print("bench_sim: valgrind not found, no instruction count")
        return
    counts: dict[bool, int] = {}
    with tempfile.TemporaryDirectory() as tmp:
        procs = {}
        for rec in (False, True):
            code = ("from sim.world import World; from sim.record import Recorder; "
                    "from tests.bench.bench_sim import gait_targets; w = World(); "
                    f"w.record(Recorder() if {rec} else None); w.step({steps}, targets=gait_targets(w, {steps}))")
            procs[rec] = subprocess.Popen(
                ["valgrind", "--tool=callgrind", "--toggle-collect=sim_step",
                 f"--callgrind-out-file={tmp}/cg_{rec}.out", sys.executable, "-c", code],
                cwd=Path(__file__).resolve().parents[2], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                text=True, env=dict(os.environ, PYTHONPATH="."))
        for rec, p in procs.items():
            try:
                _, err = p.communicate(timeout=600)
            except subprocess.TimeoutExpired:
                p.kill()
                p.communicate()
                print("bench_sim: callgrind timed out")
                return
            m = re.search(r"I\s+refs:\s+([\d,]+)", err)
            if p.returncode != 0 or m is None:
                print(f"bench_sim: callgrind failed: {err.strip().splitlines()[-1:]}")
                return
            counts[rec] = int(m.group(1).replace(",", ""))
    report("sim_instructions_per_step", counts[False] // steps, "instr")
    report("sim_record_overhead_instr", 100.0 * (counts[True] - counts[False]) / counts[False], "%")
