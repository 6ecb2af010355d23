"""A small open-loop example gait for the pictures and as a usage example of sim.rollout: the six
pitch joints (hip lj3, knee lj4, ankle lj5 of both legs), each offset + 2 harmonics of one period,
the right leg half a period behind the left (the layout of the open-loop gaits that walk on the real server),
tuned by a short CMA-ES run for forward distance without falling.

  python -m sim.example_gait --out build/sim/example_walk6.csv [--generations 30] [--seconds 6]

This is a demonstration, not the product's gait search (that belongs to a later issue); it writes
the trajectory in the teacher CSV format that `python -m sim replay` reads.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
from pathlib import Path

import numpy as np
from tqdm import tqdm

from sim.rollout import RolloutResult, rollout
from sim.world import World

JOINTS = ("lj3", "lj4", "lj5")
# parameter vector: period, then for each joint offset, a1, p1, a2, p2
START = np.array([0.26,
                  0.35, 0.25, 0.0, 0.03, 0.0,
                  -0.7, 0.25, 1.5, 0.03, 0.0,
                  0.35, 0.10, 3.0, 0.03, 0.0])
SIGMA = 0.1


def joint_angles(x: np.ndarray, t: np.ndarray) -> dict[str, np.ndarray]:
    period = float(np.clip(x[0], 0.15, 0.8))
    w = 2 * math.pi / period
    out: dict[str, np.ndarray] = {}
    for k, j in enumerate(JOINTS):
        off, a1, p1, a2, p2 = x[1 + 5 * k:6 + 5 * k]
        for side, lag in (("l", 0.0), ("r", period / 2)):
            tt = t - lag
            out[side + j] = off + a1 * np.cos(w * tt + p1) + a2 * np.cos(2 * w * tt + p2)
    return out


def targets(world: World, x: np.ndarray, seconds: float) -> np.ndarray:
    n = int(round(seconds / world.options.dt))
    t = (np.arange(n) + 1) * world.options.dt
    q = np.zeros((n, world.n_joints))
    ramp = np.clip(t / 0.5, 0, 1)
    for name, v in joint_angles(x, t).items():
        q[:, world.model.joint_index(name)] = v * ramp
    return q


def fitness(world: World, x: np.ndarray, seconds: float) -> tuple[float, RolloutResult]:
    r = rollout(targets(world, x, seconds), seconds, world=world)
    cost = -r.distance + 0.5 * abs(r.lateral) + (2.0 + (seconds - r.duration) if r.fell else 0.0)
    return cost, r


def write_csv(path: Path, x: np.ndarray, result: RolloutResult, dt: float = 0.01) -> None:
    period = float(np.clip(x[0], 0.15, 0.8))
    n = int(round(period / dt))
    dt = period / n
    t = np.arange(4 * n) * dt            # four periods: the teacher tools want at least two
    q = joint_angles(x, t)
    names = [s + j for s in ("r", "l") for j in JOINTS]
    lines = ["# format: cpgwalk-teacher 1", f"# period: {period:.6f}",
             "# source: sim.example_gait (CMA-ES demo, open loop in sim/, SimSpark physics)",
             f"# params: {' '.join(f'{v:.6g}' for v in x)}",
             f"# outcome: {result.line()}", "t," + ",".join(names)]
    for i in range(t.size):
        lines.append(f"{t[i]:.6f}," + ",".join(f"{q[nm][i]:.6f}" for nm in names))
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".gait-", suffix=".csv")
    with os.fdopen(fd, "w") as f:
        f.write("\n".join(lines) + "\n")
    _umask = os.umask(0)
    os.umask(_umask)
    os.chmod(tmp, 0o666 & ~_umask)   # mkstemp makes 0600; give the file normal permissions
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim.example_gait", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("build/sim/example_walk6.csv"))
    ap.add_argument("--generations", type=int, default=30)
    ap.add_argument("--seconds", type=float, default=6.0, help="rollout length, s")
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(argv)
    import cma

    world = World()
    es = cma.CMAEvolutionStrategy(START, SIGMA, {"seed": a.seed, "popsize": 12, "verbose": -9})
    best: tuple[float, np.ndarray, RolloutResult] | None = None
    for _ in tqdm(range(a.generations), desc="cma", unit="gen", disable=not sys.stderr.isatty()):
        xs = es.ask()
        scored = [fitness(world, np.asarray(x), a.seconds) for x in xs]
        es.tell(xs, [c for c, _ in scored])
        for x, (c, r) in zip(xs, scored):
            if best is None or c < best[0]:
                best = (c, np.asarray(x), r)
    assert best is not None
    _, x, _ = best
    check = fitness(world, x, 10.0)[1]
    write_csv(a.out, x, check)
    print(f"example_gait: 10 s check: {check.line()}")
    print(f"example_gait: wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
