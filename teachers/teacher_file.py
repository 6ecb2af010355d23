"""The teacher CSV file as teachers read it: sim.base.teacher_file (the one reader and writer of the
format) with the metadata's JSON values checked (teachers.metadata). Format: teachers/README.md.

    from teachers.teacher_file import read_teacher, write_teacher, Teacher, TeacherFileError

Every problem found in a file is raised as a TeacherFileError subclass whose str() is one line,
`FILE:LINE: what is wrong` (LINE is the 1-based line of the file). `python -m teachers.teacher_file
FILE...` checks files and prints one summary (or error) line per file.
"""
from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from sim.base import teacher_file as _base
from sim.base.teacher_file import (FORMAT_NAME, LIMIT_SLACK_RAD, MAX_FILE_BYTES, MAX_OMEGA_RAD_S, MAX_ROWS,  # noqa: F401
                                   MIN_PERIODS, MIN_SAMPLES_PER_PERIOD, MIN_TICKS_PER_PERIOD, PERIOD_REL_TOL,
                                   STEP_ABS_TOL, STEP_REL_TOL, TIME_COLUMNS, Teacher, TeacherColumnError,
                                   TeacherFileError, TeacherFormatError, TeacherMetadataError, TeacherPeriodError,
                                   TeacherTimeError, TeacherValueError, check_ticks, format_teacher)


def _check_metadata(meta: dict[str, str], lines: dict[str, int], path: str | os.PathLike[str]) -> None:
    from teachers.metadata import check_metadata   # the JSON values (posture, open_loop, ...)
    check_metadata(meta, lines, path)


def read_teacher(path: str | os.PathLike[str]) -> Teacher:
    """Read and validate a teacher file, its metadata values too; a TeacherFileError (one line) on
    any problem (sim.base.teacher_file.read_teacher)."""
    return _base.read_teacher(path, _check_metadata)


def parse_teacher(data: bytes | str, path: str | os.PathLike[str] = "<teacher>") -> Teacher:
    """Parse the text of a teacher file; `path` is only used to name the file in errors."""
    return _base.parse_teacher(data, path, _check_metadata)


def write_teacher(path: str | os.PathLike[str], teacher: Teacher) -> None:
    """Validate `teacher` by reading back its text (metadata values too), then write it atomically."""
    _base.write_teacher(path, teacher, _check_metadata)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m teachers.teacher_file", description="Check teacher CSV files (teachers/README.md) and summarise them.")
    ap.add_argument("files", nargs="+", help="teacher CSV files")
    args = ap.parse_args(argv)
    status = 0
    for f in args.files:
        try:
            tch = read_teacher(f)
        except TeacherFileError as exc:
            print(str(exc), file=sys.stderr)
            status = 1
            continue
        measured = "-" if tch.period_measured is None else f"{tch.period_measured:.6g} s"
        print(
            f"{f}: ok: {len(tch.joints)} joints ({','.join(tch.joints)}), {tch.n_samples} rows, dt {tch.dt:.6g} s, "
            f"period {tch.period:.6g} s (measured {measured}), {tch.n_periods:.3g} periods, source: {tch.source}"
        )
    return status


if __name__ == "__main__":
    # run the package's module, not this __main__ copy: one set of error classes (teachers.metadata
    # raises teachers.teacher_file's)
    from teachers.teacher_file import main as _main
    sys.exit(_main())
