"""The torso path of a replayed gait, recorded once as test data, so that a change to the simulator's
speed (ODE's build, the step's C layer) can be shown not to move the physics.

    python -m sim.walkpath record --out tests/sim/data/example_walk6_path.csv   # writes the reference
    python -m sim.walkpath compare tests/sim/data/example_walk6_path.csv        # today's path against it

The gait is the committed open-loop example, sim/examples/example_walk6.csv (`python -m
sim.example_gait --check` keeps it current), not the default teacher: retuning a teacher must not
move the simulator's reference path. The replay is `python -m sim replay sim/examples/example_walk6.csv`
(server loop, the posture from the start, the swing ramped in over 0.5 s, looped, 10 s), i.e. exactly
the rows of targets and the settle posture the CLI computes, with ODE's own LCP solver (WorldOptions.lcp =
"dantzig", rcssserver3d's), which any build of ODE 0.16.2 without fast-math computes bit for bit
(Debian's and the project's, tests/sim/test_walk_path.py); `compare` also plays it with the tree
solver. The file holds the torso position and quaternion after every step at full precision (repr
round-trips a double), and in its header the command and the ODE that computed it.
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim.options import WorldOptions
from sim.record import Recorder
from sim.trajectory import ramp_amplitude, read_trajectory
from sim.world import World

REPO = Path(__file__).resolve().parent.parent
TEACHER = REPO / "sim" / "examples" / "example_walk6.csv"
SECONDS = 10.0
RAMP_S = 0.5                       # the CLI's default --ramp
COLUMNS = ("t", "x", "y", "z", "qw", "qx", "qy", "qz")
FORMAT = "cpgwalk-walkpath 1"


class WalkPathError(ValueError):
    """A path file that cannot be read (one line, naming the file and the line)."""


def replay_path(teacher: Path = TEACHER, seconds: float = SECONDS, options: WorldOptions | None = None) -> np.ndarray:
    """(steps, 8): t, torso x y z, quaternion w x y z after each step, as `python -m sim replay` plays it."""
    w = World(options)
    tr = read_trajectory(teacher, w.joint_names)
    n = int(round(seconds / w.options.dt))
    times = (np.arange(n) + 1) * w.options.dt
    posture = tr.offset_targets(w.joint_names)
    targets = ramp_amplitude(tr.targets(w.joint_names, times, loop=True), posture, times, RAMP_S)
    w.reset(targets=posture)
    rec = Recorder()
    w.record(rec)
    w.step(n, targets=targets)
    w.record(None)
    frames = rec.frames()
    pos = frames[:, w.layout["torso_pos"][0]:w.layout["torso_pos"][0] + 3]
    quat = frames[:, w.layout["torso_quat"][0]:w.layout["torso_quat"][0] + 4]
    return np.column_stack([frames[:, w.layout["time"][0]], pos, quat])


@dataclass(frozen=True)
class WalkPath:
    rows: np.ndarray               # (steps, 8), COLUMNS
    header: dict[str, str]


def write_path(path: Path, rows: np.ndarray, header: dict[str, str]) -> None:
    lines = [f"# format: {FORMAT}"] + [f"# {k}: {v}" for k, v in header.items()] + [",".join(COLUMNS)]
    lines += [",".join(repr(float(v)) for v in r) for r in rows]
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)              # never a partial file over a good one


def read_path(path: Path) -> WalkPath:
    header: dict[str, str] = {}
    rows: list[list[float]] = []
    try:
        text = path.read_text().splitlines()
    except OSError as e:
        raise WalkPathError(f"{path}: {e.strerror}") from None
    seen_columns = False
    for no, line in enumerate(text, 1):
        if line.startswith("#"):
            k, _, v = line[1:].partition(":")
            header[k.strip()] = v.strip()
            continue
        if not seen_columns:
            if tuple(line.split(",")) != COLUMNS:
                raise WalkPathError(f"{path}:{no}: expected the column line {','.join(COLUMNS)}")
            seen_columns = True
            continue
        try:
            vals = [float(v) for v in line.split(",")]
        except ValueError:
            raise WalkPathError(f"{path}:{no}: not a row of numbers") from None
        if len(vals) != len(COLUMNS):
            raise WalkPathError(f"{path}:{no}: {len(vals)} values, expected {len(COLUMNS)}")
        rows.append(vals)
    if header.get("format") != FORMAT:
        raise WalkPathError(f"{path}:1: format is not {FORMAT!r}")
    if not rows:
        raise WalkPathError(f"{path}: no rows")
    return WalkPath(np.array(rows), header)


def deviation(a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    """How far path b is from path a: the largest horizontal and vertical torso distance over the
    run (m), over its first 2 s, at the end, and the largest quaternion difference."""
    if a.shape != b.shape:
        raise ValueError(f"paths of different lengths: {a.shape} vs {b.shape}")
    d_xy = np.hypot(a[:, 1] - b[:, 1], a[:, 2] - b[:, 2])
    early = a[:, 0] <= 2.0 + 1e-9
    return {"max_xy": float(d_xy.max()), "end_xy": float(d_xy[-1]), "max_xy_2s": float(d_xy[early].max()),
            "max_z": float(np.abs(a[:, 3] - b[:, 3]).max()),
            "max_quat": float(np.abs(a[:, 4:] - b[:, 4:]).max()),
            "identical": float(np.array_equal(a, b))}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim.walkpath", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record", help="replay the teacher and write its torso path")
    r.add_argument("--out", type=Path, required=True)
    c = sub.add_parser("compare", help="replay the teacher and compare with a recorded path")
    c.add_argument("file", type=Path)
    a = ap.parse_args(argv)
    from sim._build import ode_build, ode_configuration
    if a.cmd == "record":
        rows = replay_path(options=WorldOptions(lcp="dantzig"))
        write_path(a.out, rows, {
            "command": ("CPGWALK_ODE=debian " if ode_build().startswith("Debian") else "")
                       + f"python -m sim.walkpath record --out {a.out}",
            "replay": f"python -m sim replay {TEACHER.relative_to(REPO)} --seconds {SECONDS:g} (swing ramp {RAMP_S} s, looped, "
                      "default WorldOptions but lcp='dantzig')",
            "ode": ode_build(),
            "ode_configuration": ode_configuration()})
        print(f"wrote {a.out}: {len(rows)} steps, end at x {rows[-1, 1]:+.4f} y {rows[-1, 2]:+.4f} m")
        return 0
    try:
        ref = read_path(a.file)
    except WalkPathError as e:
        print(f"sim.walkpath: {e}", file=sys.stderr)
        return 2
    print(f"{a.file}: recorded on {ref.header.get('ode', ref.header.get('libode', '?'))}; now on {ode_build()}")
    for lcp in ("dantzig", "tree"):
        d = deviation(ref.rows, replay_path(options=WorldOptions(lcp=lcp)))
        print(f"  lcp={lcp}: {'bit-identical' if d['identical'] else 'differs'}; torso max {d['max_xy']:.4g} m horizontal "
              f"({d['max_xy_2s']:.3g} m in the first 2 s), {d['max_z']:.4g} m vertical, at 10 s {d['end_xy']:.4g} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
