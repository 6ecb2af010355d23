"""Joint-trajectory CSV files (the teacher format of teachers/README.md), read here on their own so
that sim/ does not depend on teachers/:

    # comment or `# key: value` lines (e.g. `# period: 0.24`) anywhere before the data
    t,rlj3,rlj4,rlj5,llj3,llj4,llj5
    0.00,0.10,-0.30,0.20,...

Time in s, strictly increasing, in the first column, named `t`, `time` or `time_s` (TIME_COLUMNS;
teachers.teacher_file takes the same names); angles in rad; columns named with the SimSpark joint
names, any subset of the 22 joints (the others are held at 0). Errors are one line: `FILE:LINE: what`.

This is a second, smaller reader beside teachers.teacher_file (which adds the teacher rules:
uniform step, period, joint limits, metadata), kept because sim/ sits below teachers/ and must not
import it; the two share TIME_COLUMNS, and tests/sim/test_trajectory.py reads files both accept.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np


# names of the time column users write (seconds in every case); the writers write "t"
TIME_COLUMNS = ("t", "time", "time_s")


class TrajectoryError(ValueError):
    """str() is one line: `FILE:LINE: message`."""


@dataclass(frozen=True, eq=False)
class Trajectory:
    joints: tuple[str, ...]
    t: np.ndarray                   # (n,) s, strictly increasing
    q: np.ndarray                   # (n, len(joints)) rad
    metadata: dict[str, str] = field(default_factory=dict)
    path: str | None = None

    @property
    def dt(self) -> float:
        return float((self.t[-1] - self.t[0]) / max(1, self.t.size - 1))

    @property
    def offsets(self) -> np.ndarray:
        """Each joint's offset, rad: the mean over the record (one loop of whole periods)."""
        return self.q.mean(axis=0)

    @property
    def duration(self) -> float:
        """Length of the record as one loop: n samples x step (the last sample is not the first)."""
        return float(self.t[-1] - self.t[0] + self.dt) if self.t.size > 1 else 0.0

    def sample(self, times: np.ndarray, loop: bool = True) -> np.ndarray:
        """Angles at `times` (s, measured from the first sample): linear interpolation; with loop
        the record repeats (wrapping from the last sample to the first), else it holds the ends."""
        times = np.asarray(times, dtype=np.float64)
        t0 = self.t - self.t[0]
        out = np.empty((times.size, len(self.joints)))
        if loop and self.t.size > 1:
            tt = np.mod(times, self.duration)
            tx = np.append(t0, self.duration)
            for j in range(len(self.joints)):
                out[:, j] = np.interp(tt, tx, np.append(self.q[:, j], self.q[0, j]))
        else:
            for j in range(len(self.joints)):
                out[:, j] = np.interp(times, t0, self.q[:, j])
        return out

    def targets(self, joint_names: Sequence[str], times: np.ndarray, loop: bool = True) -> np.ndarray:
        """(len(times), len(joint_names)) targets in the world's joint order, 0 for joints not in the file."""
        full = np.zeros((np.size(times), len(joint_names)))
        idx = {n: i for i, n in enumerate(joint_names)}
        s = self.sample(times, loop)
        for j, name in enumerate(self.joints):
            full[:, idx[name]] = s[:, j]
        return full

    def offset_targets(self, joint_names: Sequence[str]) -> np.ndarray:
        """(len(joint_names),) the offsets in the world's joint order, 0 for joints not in the file."""
        full = np.zeros(len(joint_names))
        idx = {n: i for i, n in enumerate(joint_names)}
        for j, name in enumerate(self.joints):
            full[idx[name]] = self.offsets[j]
        return full


def ramp_amplitude(targets: np.ndarray, offsets: np.ndarray, times: np.ndarray, ramp_s: float) -> np.ndarray:
    """Blend a gait in by its amplitude: offset + a(t) (q - offset), a rising linearly from 0 to 1
    over ramp_s. The posture (the offsets) is there from the start; only the swing grows."""
    if ramp_s <= 0:
        return targets
    a = np.clip(np.asarray(times, dtype=np.float64) / ramp_s, 0.0, 1.0)[:, None]
    return offsets[None, :] + a * (targets - offsets[None, :])


def read_trajectory(path: str | Path, known_joints: Sequence[str] | None = None) -> Trajectory:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise TrajectoryError(f"{path}: cannot read: {e.strerror}") from None
    except UnicodeDecodeError:
        raise TrajectoryError(f"{path}: not UTF-8 text") from None
    meta: dict[str, str] = {}
    header: list[str] | None = None
    rows: list[list[float]] = []
    for no, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#"):
            body = line[1:].strip()
            if ":" in body and header is None:
                k, v = body.split(":", 1)
                if k.strip() and " " not in k.strip():
                    meta[k.strip()] = v.strip()
            continue
        cells = [c.strip() for c in line.split(",")]
        if header is None:
            if not cells or cells[0] not in TIME_COLUMNS:
                raise TrajectoryError(f"{path}:{no}: header must start with the time column "
                                      f"({', '.join(repr(c) for c in TIME_COLUMNS)}), got {cells[0]!r}")
            names = cells[1:]
            if not names:
                raise TrajectoryError(f"{path}:{no}: header names no joint")
            for n in names:
                if known_joints is not None and n not in known_joints:
                    raise TrajectoryError(f"{path}:{no}: unknown joint {n!r}")
            dup = {n for n in names if names.count(n) > 1}
            if dup:
                raise TrajectoryError(f"{path}:{no}: duplicate column {sorted(dup)[0]!r}")
            header = cells
            continue
        if len(cells) != len(header):
            raise TrajectoryError(f"{path}:{no}: {len(cells)} values, header has {len(header)} columns")
        try:
            vals = [float(c) for c in cells]
        except ValueError:
            bad = next(c for c in cells if not _is_float(c))
            raise TrajectoryError(f"{path}:{no}: not a number: {bad!r}") from None
        for c, v in zip(header, vals):
            if not math.isfinite(v):
                raise TrajectoryError(f"{path}:{no}: {c} is not finite ({v})")
        if rows and not vals[0] > rows[-1][0]:
            raise TrajectoryError(f"{path}:{no}: time {vals[0]} does not increase (previous {rows[-1][0]})")
        rows.append(vals)
    if header is None:
        raise TrajectoryError(f"{path}: no header line 't,<joint names...>'")
    if len(rows) < 2:
        raise TrajectoryError(f"{path}: needs at least 2 samples, has {len(rows)}")
    a = np.array(rows)
    return Trajectory(tuple(header[1:]), a[:, 0].copy(), a[:, 1:].copy(), meta, str(path))


def _is_float(c: str) -> bool:
    try:
        float(c)
        return True
    except ValueError:
        return False
