"""The example gait: the parametrisation behind sim/examples/example_walk6.csv, the simulator's own
test gait (fast short steps with flight phases, 4.6 m in 10 s open loop) that tests and examples
replay (sim, the SimSpark bridge, the HIL tests, the fuzzer's seeds) independently of the teachers.

The six pitch joints (hip lj3, knee lj4, ankle lj5 of both legs), each offset + 2 harmonics of one
period, the right leg half a period behind the left. Its parameters were found once by a short
CMA-ES run and are recorded in the file (`# params:`, 6 digits); the file itself is the record of
that run (its rows and its `# outcome:` line came from the full-precision parameters, so they are
not regenerated). The search is teachers.search's (which started from this gait); the product's
teacher is teachers/walk6.csv (teachers.default_teacher()), not this one.

  python -m sim.example_gait --check    # the file's rows are what its recorded parameters give
"""
from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from sim.base.paths import REPO_ROOT
from sim.trajectory import read_trajectory

EXAMPLE = REPO_ROOT / "sim" / "examples" / "example_walk6.csv"
JOINTS = ("lj3", "lj4", "lj5")
# params and rows are both printed with 6 digits: they agree to ~1e-5 rad (a 1e-3 change of one
# parameter moves the rows by 1.5e-4)
ROW_TOL_RAD = 3e-5


def joint_angles(x: np.ndarray, t: np.ndarray) -> dict[str, np.ndarray]:
    """x = period, then for each joint offset, a1, p1, a2, p2 (the file's `# params:`)."""
    period = float(np.clip(x[0], 0.15, 0.8))
    w = 2 * math.pi / period
    out: dict[str, np.ndarray] = {}
    for k, j in enumerate(JOINTS):
        off, a1, p1, a2, p2 = x[1 + 5 * k:6 + 5 * k]
        for side, lag in (("l", 0.0), ("r", period / 2)):
            tt = t - lag
            out[side + j] = off + a1 * np.cos(w * tt + p1) + a2 * np.cos(2 * w * tt + p2)
    return out


def recorded_params(path: Path = EXAMPLE) -> np.ndarray:
    line = next(ln for ln in path.read_text().splitlines() if ln.startswith("# params:"))
    return np.array([float(v) for v in line.split(":", 1)[1].split()])


def row_error(path: Path = EXAMPLE) -> float:
    """The largest difference, rad, between the file's rows and its recorded parameters' gait."""
    tr = read_trajectory(path)
    q = joint_angles(recorded_params(path), tr.t)
    if set(q) != set(tr.joints):
        raise ValueError(f"{path}: joints {' '.join(tr.joints)}, the gait has {' '.join(sorted(q))}")
    return max(float(np.abs(tr.q[:, k] - q[name]).max()) for k, name in enumerate(tr.joints))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim.example_gait", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", action="store_true", required=True, help="compare the file with its parameters")
    ap.add_argument("file", type=Path, nargs="?", default=EXAMPLE, help="default the committed example")
    a = ap.parse_args(argv)
    try:
        err = row_error(a.file)
    except (OSError, ValueError, StopIteration) as e:
        print(f"example_gait: {a.file}: {e or 'no # params: line'}", file=sys.stderr)
        return 2
    ok = err <= ROW_TOL_RAD
    print(f"example_gait: {a.file}: rows within {err:.2g} rad of the recorded parameters' gait "
          f"({'ok' if ok else 'NOT within'} {ROW_TOL_RAD:g} rad)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
