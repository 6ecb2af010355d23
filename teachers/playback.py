"""Play a teacher for as long as needed: loop its whole periods and sample it at any instant."""
from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from teachers.teacher_file import Teacher


class LoopedTeacher:
    """The teacher repeated end to end, sampled by linear interpolation.

    Only the whole periods of the record are looped (m = floor(duration / period) periods from the
    first sample), so the seam joins one period's end to the next period's start, not the record's
    arbitrary end to its start. Linear interpolation between samples: at the 5 ms step of the
    synthetic teacher its error is below 1e-4 rad, and the controller's 20 ms ticks fall on samples.
    """

    def __init__(self, teacher: Teacher) -> None:
        self.teacher = teacher
        self.n_loop_periods = max(1, int(math.floor(teacher.duration / teacher.period + 1e-9)))
        self.loop_s = self.n_loop_periods * teacher.period
        grid = teacher.t - teacher.t[0]
        keep = grid < self.loop_s - 1e-12
        self._grid = np.append(grid[keep], self.loop_s)
        self._q = np.vstack([teacher.q[keep], teacher.q[:1]])  # the seam: period end = start

    def at(self, times: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """Teacher angles (len(times) x n_joints, rad) at `times` s after the first sample.

        An instant within a millionth of a step of a sample gets that sample exactly (no rounding
        noise from the modulo), so ticks that fall on samples replay the file's values bit for bit.
        """
        tau = np.mod(np.asarray(times, dtype=np.float64), self.loop_s)
        out = np.stack([np.interp(tau, self._grid, self._q[:, j]) for j in range(self._q.shape[1])], axis=1)
        dt = self.teacher.dt
        u = tau / dt
        k = np.rint(u).astype(np.int64)
        on = (np.abs(u - k) < 1e-6) & (k >= 0) & (k < self._q.shape[0])
        out[on] = self._q[k[on]]
        return out
