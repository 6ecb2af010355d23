"""Joint trajectories for open-loop playback, read from teacher-format CSV files (teachers/README.md):

    # comment or `# key: value` lines (e.g. `# period: 0.24`) before the header
    t,rlj3,rlj4,rlj5,llj3,llj4,llj5
    0.00,0.10,-0.30,0.20,...

Read by the one reader of the format, sim.base.teacher_file.read_table: its syntax (time in s,
strictly increasing, in the first column named `t`, `time` or `time_s`; angles in rad; columns named
with the SimSpark joint names, any subset of the 22 joints, the others held at 0) without the
teacher rules (uniform step, limits, period), so any sampled trajectory replays. Errors are one
line: `FILE:LINE: what`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from sim.base.teacher_file import TIME_COLUMNS, TeacherFileError, read_table  # noqa: F401  (TIME_COLUMNS: the names users write)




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
    """The file's joints, times and angles (sim.base.teacher_file.read_table); TrajectoryError (one
    line) on any problem, also for a joint not in known_joints (e.g. the world's)."""
    try:
        tab = read_table(path)
    except TeacherFileError as e:
        raise TrajectoryError(str(e)) from None
    if known_joints is not None:
        for n in tab.joints:
            if n not in known_joints:
                raise TrajectoryError(f"{path}:{tab.header_line}: joint {n!r} is not one of {' '.join(known_joints)}")
    return Trajectory(tab.joints, tab.t, tab.q, {k: v for k, v in tab.metadata.items()}, str(path))
