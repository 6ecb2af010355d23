"""Simulator speed at the server's step (dWorldStep, 0.02 s), one core: standing, a squat gait on
both feet, and the committed walking teacher (teachers/walk6.csv, the server loop), each with the
step's LCP solved by the tree solver (the default) and, in the same run, by ODE's own Dantzig
solver, so the ratio does not depend on what else the machine is doing; callgrind instruction
counts, which do not depend on it at all; one 10 s rollout; walking rollouts through a pool of 2.

Each figure is printed beside its anchor: the numbers issue 15 started from (sim/README.md, Speed),
or, where the issue gives none, this bench at commit fc53dc9 (before the speed work) on the same
machine."""
from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from sim.options import WorldOptions
from sim.record import Recorder
from sim.rollout import rollout
from sim.trajectory import read_trajectory
from sim.world import World
from tests.bench.common import report

SECONDS = 10.0
REPEATS = 3
REPO = Path(__file__).resolve().parents[2]
ANCHORS = {   # issue 15's figures; (*) this bench at fc53dc9 on the same machine
    "sim_rtf_stand": "64.6 x", "sim_rtf_gait": "72 x", "sim_rtf_walk": "72 x", "sim_rtf_stand_cpu": "64.6 x", "sim_rtf_gait_cpu": "72 x", "sim_rtf_walk_cpu": "72 x", "sim_us_per_step": "277 us",
    "sim_us_per_step_cpu": "487 us (*)", "sim_rollout_10s": "326 ms (*)", "sim_walk_rollouts_per_s_pool2": "3.73 1/s (*)",
    "sim_rtf_walk_pool2": "37.3 x (*)", "sim_instructions_per_step": "4.57e+06 instr",
    "sim_instructions_per_step_walk": "3.28e+06 instr (*)", "sim_record_overhead": "1.12 % (*)",
    "sim_record_overhead_instr": "0.006 % (*)",
}


def anchored(name: str, value: float, unit: str) -> None:
    report(name, value, unit, ANCHORS.get(name))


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


def walk_targets(w: World, n: int) -> np.ndarray:
    """teachers/walk6.csv as `python -m sim replay` plays it (looped, 0.5 s blend-in)."""
    tr = read_trajectory(REPO / "teachers" / "walk6.csv", w.joint_names)
    times = (np.arange(n) + 1) * w.options.dt
    return tr.targets(w.joint_names, times, loop=True) * np.clip(times / 0.5, 0, 1)[:, None]


CPU: dict[str, float] = {}
OTHER_THREADS_NS = [0, 0]   # CPU time of the timed loops: [threads other than the caller, all threads]


def _thread_ns() -> dict[int, int]:
    """CPU time (ns) of each thread of this process, from /proc (empty where there is none)."""
    import os
    out: dict[int, int] = {}
    try:
        for t in os.listdir("/proc/self/task"):
            with open(f"/proc/self/task/{t}/schedstat") as f:
                out[int(t)] = int(f.read().split()[0])
    except OSError:
        pass
    return out


def _best_wall(w: World, n: int, targets: np.ndarray | None, record: bool = False, tag: str = "") -> float:
    """Best wall time of REPEATS runs (and the best process CPU time, kept in CPU[tag]: on a
    shared machine it shows what the step costs when other processes take the cores)."""
    best, best_cpu = float("inf"), float("inf")
    for _ in range(REPEATS):
        w.reset()
        w.record(Recorder() if record else None)
        th0 = _thread_ns()
        t0, c0 = time.perf_counter(), time.process_time()
        w.step(n, targets=targets)
        th1 = _thread_ns()
        me = threading.get_native_id()
        for t, ns in th1.items():
            d = ns - th0.get(t, 0)
            OTHER_THREADS_NS[1] += d
            if t != me:
                OTHER_THREADS_NS[0] += d
        best = min(best, time.perf_counter() - t0)
        best_cpu = min(best_cpu, time.process_time() - c0)
        if w.fallen:
            raise RuntimeError("bench_sim: the robot fell; the figure would time a robot lying still")
    CPU[tag] = best_cpu
    return best


def main() -> int:
    from sim._build import ode_build
    w = World()
    dz = World(WorldOptions(lcp="dantzig"))
    print(f"bench_sim: {ode_build()}; LCP solver {w.lcp} (ODE's Dantzig alongside for the ratio)")
    n = int(round(SECONDS / w.options.dt))
    gait, walk = gait_targets(w, n), walk_targets(w, n)
    # tree and Dantzig interleaved, best of each: the ratio is what this machine allows right now
    times: dict[str, float] = {}
    for world, solver in ((w, "tree"), (dz, "dantzig")):
        times[f"stand_{solver}"] = _best_wall(world, n, None, tag=f"stand_{solver}")
        times[f"gait_{solver}"] = _best_wall(world, n, gait, tag=f"gait_{solver}")
        times[f"walk_{solver}"] = _best_wall(world, n, walk, tag=f"walk_{solver}")
    anchored("sim_rtf_stand", SECONDS / times["stand_tree"], "x")
    anchored("sim_rtf_gait", SECONDS / times["gait_tree"], "x")
    anchored("sim_rtf_walk", SECONDS / times["walk_tree"], "x")
    anchored("sim_us_per_step", 1e6 * times["gait_tree"] / n, "us")
    anchored("sim_us_per_step_cpu", 1e6 * CPU["gait_tree"] / n, "us")
    anchored("sim_us_per_step_walk", 1e6 * times["walk_tree"] / n, "us")
    # the same on process CPU time: what one core gives when this process has it (the machine is
    # shared, so wall time also counts the waits for a core; the anchors were measured on wall time)
    anchored("sim_rtf_stand_cpu", SECONDS / CPU["stand_tree"], "x")
    anchored("sim_rtf_gait_cpu", SECONDS / CPU["gait_tree"], "x")
    anchored("sim_rtf_walk_cpu", SECONDS / CPU["walk_tree"], "x")
    anchored("sim_us_per_step_walk_cpu", 1e6 * CPU["walk_tree"] / n, "us")
    anchored("sim_rtf_walk_dantzig_cpu", SECONDS / CPU["walk_dantzig"], "x")
    anchored("sim_rtf_gait_dantzig", SECONDS / times["gait_dantzig"], "x")
    anchored("sim_rtf_walk_dantzig", SECONDS / times["walk_dantzig"], "x")
    anchored("sim_speedup_tree_gait", CPU["gait_dantzig"] / CPU["gait_tree"], "x")
    anchored("sim_speedup_tree_walk", CPU["walk_dantzig"] / CPU["walk_tree"], "x")
    # issue 15 saw more CPU than wall time: what threads other than the stepping one did meanwhile
    import os
    names = sorted({open(f"/proc/self/task/{t}/comm").read().strip() for t in os.listdir("/proc/self/task")}) \
        if os.path.isdir("/proc/self/task") else []
    print(f"bench_sim: {len(os.listdir('/proc/self/task')) if names else '?'} threads in this process ({', '.join(names)}; "
          "numpy's OpenBLAS starts one worker per further core at import)")
    anchored("sim_other_threads_cpu", 100.0 * OTHER_THREADS_NS[0] / max(OTHER_THREADS_NS[1], 1), "%")
    # recording on/off interleaved, best of each: the least noisy wall-clock comparison
    # (process CPU time: preemption by other processes does not count)
    plain, recorded = float("inf"), float("inf")
    for _ in range(REPEATS):
        _best_wall(w, n, gait, record=False, tag="plain")
        plain = min(plain, CPU["plain"])
        _best_wall(w, n, gait, record=True, tag="rec")
        recorded = min(recorded, CPU["rec"])
    w.record(None)
    anchored("sim_record_overhead", 100.0 * (recorded - plain) / plain, "%")
    best = float("inf")
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        r = rollout(gait, SECONDS, world=w)
        if r.fell:
            print("bench_sim: the rollout fell")
            return 1
        best = min(best, time.perf_counter() - t0)
    anchored("sim_rollout_10s", 1e3 * best, "ms")
    # the search's view: 10 s walking rollouts (the example gait) through a pool of 2 processes
    from sim.rollout import RolloutPool
    tr = read_trajectory(REPO / "sim" / "examples" / "example_walk6.csv", w.joint_names)
    times_s = (np.arange(n) + 1) * w.options.dt
    ex = tr.targets(w.joint_names, times_s) * np.clip(times_s / 0.5, 0, 1)[:, None]
    batch = [ex * (1 + 1e-3 * k) for k in range(16)]
    with RolloutPool(workers=2, seconds=SECONDS) as pool:
        pool.map(batch[:2], timeout=300)                 # start-up (spawn, build the worlds)
        t0 = time.perf_counter()
        res = pool.map(batch, timeout=300)
        wall = time.perf_counter() - t0
    anchored("sim_walk_rollouts_per_s_pool2", len(batch) / wall, "1/s")
    anchored("sim_rtf_walk_pool2", sum(r.duration for r in res) / wall, "x")
    _instructions()
    return 0


def _callgrind(code: str, out: str, toggle: str = "sim_step") -> "subprocess.Popen[str]":
    import os
    import subprocess
    import sys
    return subprocess.Popen(
        ["valgrind", "--tool=callgrind", f"--toggle-collect={toggle}", f"--callgrind-out-file={out}",
         sys.executable, "-c", code],
        cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=dict(os.environ, PYTHONPATH="."))


def _top(out: str, k: int = 5) -> list[str]:
    """The k functions with the most instructions of their own in a callgrind file."""
    import re
    import subprocess
    try:
        text = subprocess.run(["callgrind_annotate", "--threshold=100", out], capture_output=True, text=True,
                              timeout=120).stdout
    except (OSError, subprocess.TimeoutExpired):
        return ["(callgrind_annotate failed)"]
    rows = []
    for line in text.split("file:function", 1)[-1].splitlines():
        m = re.match(r"\s*[\d,]+\s+\(\s*([\d.]+)%\)\s+\S*?:(.+?)(?:\s+\[.*\])?$", line)
        if m:
            fn = re.sub(r"\(.*\)", "", m.group(2)).replace("void ", "").strip()
            rows.append(f"{m.group(1)} % {fn}")
        if len(rows) == k:
            break
    return rows


def _instructions(steps: int = 100) -> None:
    """Instructions per step under callgrind (counted inside sim_step only): the gait case with and
    without recording, and the 10 s walk with either LCP solver: figures that do not depend on what
    else runs on the machine."""
    import re
    import shutil
    import subprocess
    import tempfile

    if shutil.which("valgrind") is None:
        print("bench_sim: valgrind not found, no instruction count")
        return
    runs = {
        "gait": (steps, "from sim.world import World; from tests.bench.bench_sim import gait_targets; "
                        f"w = World(); w.step({steps}, targets=gait_targets(w, {steps}))"),
        "gait_rec": (steps, "from sim.world import World; from sim.record import Recorder; "
                            "from tests.bench.bench_sim import gait_targets; w = World(); w.record(Recorder()); "
                            f"w.step({steps}, targets=gait_targets(w, {steps}))"),
    }
    nw = int(round(SECONDS / 0.02))
    for lcp in ("tree", "dantzig"):
        runs[f"walk_{lcp}"] = (nw, "from sim.world import World; from sim.options import WorldOptions; "
                                   "from tests.bench.bench_sim import walk_targets; "
                                   f"w = World(WorldOptions(lcp={lcp!r})); w.step({nw}, targets=walk_targets(w, {nw}))")
    counts: dict[str, int] = {}
    with tempfile.TemporaryDirectory() as tmp:
        names = list(runs)
        for pair in (names[:2], names[2:]):       # two at a time: this machine has 2 cores
            procs = {k: _callgrind(runs[k][1], f"{tmp}/cg_{k}.out") for k in pair}
            for k, p in procs.items():
                try:
                    _, err = p.communicate(timeout=900)
                except subprocess.TimeoutExpired:
                    for q in procs.values():
                        q.kill()
                        q.communicate()
                    print("bench_sim: callgrind timed out")
                    return
                m = re.search(r"I\s+refs:\s+([\d,]+)", err)
                if p.returncode != 0 or m is None:
                    print(f"bench_sim: callgrind failed: {err.strip().splitlines()[-1:]}")
                    return
                counts[k] = int(m.group(1).replace(",", "")) // runs[k][0]
        for k in ("walk_dantzig", "walk_tree"):
            print(f"bench_sim: profile {k} (self, callgrind): " + "; ".join(_top(f"{tmp}/cg_{k}.out")))
    anchored("sim_instructions_per_step", counts["gait"], "instr")
    anchored("sim_record_overhead_instr", 100.0 * (counts["gait_rec"] - counts["gait"]) / counts["gait"], "%")
    anchored("sim_instructions_per_step_walk", counts["walk_tree"], "instr")
    anchored("sim_instructions_per_step_walk_dantzig", counts["walk_dantzig"], "instr")
    anchored("sim_instructions_ratio_walk", counts["walk_dantzig"] / counts["walk_tree"], "x")


if __name__ == "__main__":
    raise SystemExit(main())
