"""teacher_file - the teacher CSV reader (teachers/teacher_file.py, parse_teacher).

Input: the file's bytes. Checks: it reads, or raises only TeacherFileError whose text is one line
`fuzz.csv[:LINE]: ...`; a teacher that reads satisfies the format's rules (uniform increasing
time, finite values inside the joints' limits, at least 8 samples a period and two periods), and
what the writer makes of it reads back the same (joints, values to the 9 written decimals,
period).
"""
from __future__ import annotations

import numpy as np

from teachers.nao_joints import JOINTS
from teachers.teacher_file import (LIMIT_SLACK_RAD, MIN_PERIODS, MIN_SAMPLES_PER_PERIOD, TeacherFileError,
                                   format_teacher, parse_teacher)

NAME = "fuzz.csv"


def one_input(data: bytes) -> None:
    try:
        t = parse_teacher(data, NAME)
    except TeacherFileError as e:
        msg = str(e)
        assert msg.startswith(NAME) and "\n" not in msg and "\r" not in msg, repr(msg)
        return
    assert t.t.size >= 2 and np.all(np.diff(t.t) > 0) and np.all(np.isfinite(t.q))
    for j, name in enumerate(t.joints):
        lo, hi = JOINTS[name].lower_rad - LIMIT_SLACK_RAD, JOINTS[name].upper_rad + LIMIT_SLACK_RAD
        assert np.all((t.q[:, j] >= lo) & (t.q[:, j] <= hi)), name
    assert t.period >= MIN_SAMPLES_PER_PERIOD * t.dt * (1 - 1e-9)
    assert t.duration >= MIN_PERIODS * t.period * (1 - 1e-9)
    back = parse_teacher(format_teacher(t), NAME)
    assert back.joints == t.joints and back.q.shape == t.q.shape
    assert np.max(np.abs(back.q - t.q)) <= 6e-10 and abs(back.period - t.period) <= 1e-11 * t.period
