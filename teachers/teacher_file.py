"""The teacher CSV file: a typed reader and an atomic writer (format: teachers/README.md).

    from teachers.teacher_file import read_teacher, write_teacher, Teacher, TeacherFileError

Every problem found in a file is raised as a TeacherFileError subclass whose str() is one line,
`FILE:LINE: what is wrong` (LINE is the 1-based line of the file). `python -m teachers.teacher_file
FILE...` checks files and prints one summary (or error) line per file.
"""
from __future__ import annotations

import argparse
import math
import os
import re
import stat
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from sim.trajectory import TIME_COLUMNS   # "t", "time", "time_s": the names sim replay takes too
from teachers import atomic
from teachers.nao_joints import JOINT_NAMES, JOINTS
from teachers.period import estimate_period

FORMAT_NAME = "cpgwalk-teacher 1"
# A step counts as uniform when within this fraction of the file's first step (text rounding of
# the time column is far below it; real sampling jitter of a recorded gait would not be).
STEP_REL_TOL = 1e-3
STEP_ABS_TOL = 1e-9
# Declared and measured period must agree within max(this fraction, one sample).
PERIOD_REL_TOL = 0.02
MIN_PERIODS = 2.0
# Fewer samples per period than this cannot describe offset + several harmonics.
MIN_SAMPLES_PER_PERIOD = 8
# Joint limits are checked with this slack (rad): values written at the limit must pass.
LIMIT_SLACK_RAD = 1e-6
# Size bounds, checked before reading and while parsing: 22 joints sampled at 1 ms for 4 minutes
# fit (about 55 MB); a file 10 times that is a mistake, and reading one must not take gigabytes.
MAX_FILE_BYTES = 64 * 2**20
MAX_ROWS = 1_000_000
# The controller sees the teacher once per tick: fewer ticks per period than this cannot carry
# offset + several harmonics (the same bound as MIN_SAMPLES_PER_PERIOD for the file's own samples),
# and the learned frequency travels in CTRL_STATUS.omega, 0..65.535 rad/s (firmware/proto/cpgwalk.dbc).
MIN_TICKS_PER_PERIOD = 8
MAX_OMEGA_RAD_S = 65.535
_ROW_CHUNK = 65536   # rows are parsed into float arrays of this many rows, not Python lists

_KEY_RE = re.compile(r"^([A-Za-z_][A-Za-z0-9_.-]*)\s*:\s*(.*)$")
_NUMBER_RE = re.compile(r"^[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?$")
_NONFINITE_RE = re.compile(r"^[+-]?(?:nan|inf|infinity)$", re.IGNORECASE)


# ----------------------------------------------------------------------------------------- errors
class TeacherFileError(ValueError):
    """A teacher file is unusable. str() is one line: `FILE:LINE: message`."""

    def __init__(self, path: str | os.PathLike[str], line: int | None, message: str) -> None:
        self.path = str(path)
        self.line = line
        self.message = message
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {message}")


class TeacherFormatError(TeacherFileError):
    """Not readable as a teacher file: encoding, header row, column count, non-numbers."""


class TeacherColumnError(TeacherFormatError):
    """Wrong columns: a missing or extra value in a row, or an unknown/duplicate joint name."""


class TeacherValueError(TeacherFileError):
    """A number that is not usable: NaN, infinite, or outside the joint's limits."""


class TeacherTimeError(TeacherFileError):
    """The time column does not strictly increase by a uniform step."""


class TeacherPeriodError(TeacherFileError):
    """The period: undeclared and undetectable, disagreeing with the data, or too few periods."""


class TeacherMetadataError(TeacherFileError):
    """A '# key: value' line is malformed, duplicated, or its value is not valid."""


# ---------------------------------------------------------------------------------------- teacher
@dataclass(frozen=True, eq=False)
class Teacher:
    """One teacher trajectory: q[i, j] is joint `joints[j]` in rad at time t[i] s."""

    joints: tuple[str, ...]
    t: npt.NDArray[np.float64]
    q: npt.NDArray[np.float64]
    period: float  # s; declared in the file, or measured when the file declares none
    metadata: dict[str, str] = field(default_factory=dict)  # every other '# key: value'
    period_measured: float | None = None  # s, from the autocorrelation (None if not measured)
    path: str | None = None
    metadata_lines: dict[str, int] = field(default_factory=dict)  # key -> its 1-based line (errors)

    def __post_init__(self) -> None:
        t = np.ascontiguousarray(self.t, dtype=np.float64)
        q = np.ascontiguousarray(self.q, dtype=np.float64)
        if t.ndim != 1 or q.ndim != 2 or q.shape != (t.size, len(self.joints)):
            raise ValueError(f"Teacher: shapes t {t.shape}, q {q.shape}, {len(self.joints)} joints")
        object.__setattr__(self, "joints", tuple(self.joints))
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "metadata", dict(self.metadata))

    @property
    def n_samples(self) -> int:
        return int(self.t.size)

    @property
    def dt(self) -> float:
        """Sample step (s), from the whole record (less rounding than any single step)."""
        return float((self.t[-1] - self.t[0]) / (self.t.size - 1))

    @property
    def duration(self) -> float:
        """Time the samples cover, n * dt (s): the length of the record when it is looped."""
        return self.n_samples * self.dt

    @property
    def n_periods(self) -> float:
        return self.duration / self.period

    @property
    def source(self) -> str:
        return self.metadata.get("source", "")

    def column(self, joint: str) -> npt.NDArray[np.float64]:
        return self.q[:, self.joints.index(joint)]


# ----------------------------------------------------------------------------------------- reader
def read_teacher(path: str | os.PathLike[str]) -> Teacher:
    """Read and validate a teacher file; raises a TeacherFileError (one line) on any problem.
    The size is checked before anything is read (MAX_FILE_BYTES), and only a regular file is
    opened (a FIFO or a device would block or never end)."""
    try:
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):
            kind = "a directory" if stat.S_ISDIR(st.st_mode) else "not a regular file"
            raise TeacherFormatError(path, None, f"{kind}; a teacher is a CSV file")
        _check_size(st.st_size, path)
        with open(path, "rb") as fh:
            data = fh.read(MAX_FILE_BYTES + 1)   # bounded even if it grew since the stat
    except OSError as exc:
        raise TeacherFormatError(path, None, f"cannot read the file ({exc.strerror or exc})") from None
    return parse_teacher(data, path)


def _check_size(n_bytes: int, path: str | os.PathLike[str]) -> None:
    if n_bytes > MAX_FILE_BYTES:
        raise TeacherFormatError(
            path, None, f"{n_bytes} bytes ({n_bytes / 2**20:.0f} MiB): a teacher file may have at most "
                        f"{MAX_FILE_BYTES // 2**20} MiB and {MAX_ROWS} rows (a few periods are enough; it is looped)")


def check_ticks(teacher: Teacher, tick_s: float, max_omega: float | None = MAX_OMEGA_RAD_S) -> None:
    """Refuse a teacher the controller cannot follow at this tick (s): fewer than
    MIN_TICKS_PER_PERIOD ticks per period, or (on the bus) a frequency beyond CTRL_STATUS.omega's
    range, max_omega rad/s (None: no such limit, e.g. the core run offline)."""
    line = teacher.metadata_lines.get("period")
    n = teacher.period / tick_s
    if n < MIN_TICKS_PER_PERIOD:
        raise TeacherPeriodError(
            teacher.path or "<teacher>", line,
            f"period {teacher.period:.4g} s ({1 / teacher.period:.3g} Hz) is only {n:.3g} controller ticks of "
            f"{tick_s * 1000:g} ms; the controller needs at least {MIN_TICKS_PER_PERIOD} ticks per period "
            f"(a period of at least {MIN_TICKS_PER_PERIOD * tick_s:.3g} s at this tick)")
    omega = 2 * math.pi / teacher.period
    if max_omega is not None and omega > max_omega:
        raise TeacherPeriodError(
            teacher.path or "<teacher>", line,
            f"period {teacher.period:.4g} s is omega = {omega:.4g} rad/s, beyond the {max_omega:g} rad/s "
            f"the controller reports on the bus (CTRL_STATUS.omega)")


def parse_teacher(data: bytes | str, path: str | os.PathLike[str] = "<teacher>") -> Teacher:
    """Parse the text of a teacher file; `path` is only used to name the file in errors."""
    _check_size(len(data), path)
    if isinstance(data, bytes):
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            line = data[: exc.start].count(b"\n") + 1
            raise TeacherFormatError(path, line, "not UTF-8 text") from None
    else:
        text = data
    if text.startswith("\ufeff"):  # a BOM from a spreadsheet export
        text = text[1:]
    lines = _lines(text)
    meta, meta_lines, header_idx, header = _parse_preamble(lines, path)
    if header is None:
        raise TeacherFormatError(path, max(1, header_idx), "no header row 't,<joint names>' found")
    joints = _parse_header(header, header_idx + 1, path)
    t, q, row_lines = _parse_rows(lines, header_idx, joints, path)

    fmt = meta.pop("format", None)
    if fmt is not None and fmt != FORMAT_NAME:
        raise TeacherMetadataError(path, meta_lines["format"], f"unknown format {fmt!r} (this reader knows {FORMAT_NAME!r})")
    if not meta.get("source"):
        raise TeacherMetadataError(path, meta_lines.get("source", 1), "no '# source: ...' line (where the trajectory comes from)")
    declared = None
    if "period" in meta:
        declared = _parse_period_value(meta.pop("period"), meta_lines["period"], path)

    dt = float((t[-1] - t[0]) / (t.size - 1))
    duration = t.size * dt
    last_line = row_lines[-1]
    if declared is not None:
        _check_period_fits(declared, dt, duration, meta_lines["period"], last_line, path)
    est = estimate_period(q, dt)
    if declared is None:
        if est is None:
            raise TeacherPeriodError(path, header_idx + 1, "no '# period:' line and no detectable period in the data (they do not repeat)")
        _check_period_fits(est.period, dt, duration, None, last_line, path)
        period = est.period
    else:
        if est is None:
            raise TeacherPeriodError(path, meta_lines["period"], f"no detectable period in the data (declared {declared:g} s, but they do not repeat)")
        tol = max(PERIOD_REL_TOL * declared, dt)
        if abs(est.period - declared) > tol:
            raise TeacherPeriodError(
                path, meta_lines["period"], f"declared period {declared:g} s, but the data repeat every {est.period:.4g} s"
            )
        period = declared
    from teachers.metadata import check_metadata   # the JSON values (posture, open_loop, ...)
    check_metadata(meta, meta_lines, path)
    return Teacher(
        joints=joints, t=t, q=q, period=period, metadata=meta,
        period_measured=None if est is None else est.period, path=str(path),
        metadata_lines={k: v for k, v in meta_lines.items() if k in meta or k == "period"},
    )


def _lines(text: str) -> Iterator[str]:
    """The lines of `text` one at a time (\n, \r\n or \r ends), never a list of every line of a
    large file (and no io.StringIO, which holds 4 bytes a character)."""
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    pos, end = 0, len(text)
    while pos < end:
        nl = text.find("\n", pos)
        if nl < 0:
            yield text[pos:]
            return
        yield text[pos:nl]
        pos = nl + 1


def _parse_preamble(lines: Iterator[str], path: str | os.PathLike[str]) -> tuple[dict[str, str], dict[str, int], int, str | None]:
    """The '# key: value' lines up to the header row. Returns (metadata, key -> line, index of the
    header row (or of the last line when there is none), the header row or None)."""
    meta: dict[str, str] = {}
    where: dict[str, int] = {}
    idx = -1
    for idx, raw in enumerate(lines):
        s = raw.strip()
        if not s:
            continue
        if not s.startswith("#"):
            return meta, where, idx, raw
        m = _KEY_RE.match(s[1:].strip())
        if m is None:
            continue  # a free comment
        key, value = m.group(1).lower(), m.group(2).strip()
        if key in meta:
            raise TeacherMetadataError(path, idx + 1, f"'{key}' given twice (first on line {where[key]})")
        meta[key] = value
        where[key] = idx + 1
    return meta, where, idx + 1, None


def _parse_header(raw: str, lineno: int, path: str | os.PathLike[str]) -> tuple[str, ...]:
    cols = [c.strip() for c in raw.split(",")]
    if cols[0] not in TIME_COLUMNS:
        if _NUMBER_RE.match(cols[0]):
            raise TeacherFormatError(path, lineno, "data before the header row: the first line after the '#' lines must be 't,<joint names>'")
        raise TeacherColumnError(path, lineno, f"the first column must be the time 't' (or 'time', 'time_s'), not {cols[0]!r}")
    if len(cols) < 2:
        raise TeacherColumnError(path, lineno, "the header names no joint columns after 't'")
    seen: dict[str, int] = {}
    for i, name in enumerate(cols[1:], start=2):
        if not name:
            raise TeacherColumnError(path, lineno, f"column {i} of the header has no name")
        if name not in JOINTS:
            hint = ""
            low = name.lower()
            if low in JOINTS:
                hint = f" (did you mean {low!r}?)"
            raise TeacherColumnError(
                path, lineno, f"unknown joint {name!r} in column {i}{hint}; SimSpark joint names are {', '.join(JOINT_NAMES)}"
            )
        if name in seen:
            raise TeacherColumnError(path, lineno, f"joint {name!r} named twice (columns {seen[name]} and {i})")
        seen[name] = i
    return tuple(cols[1:])


def _parse_number(field_text: str, column: str, lineno: int, path: str | os.PathLike[str]) -> float:
    s = field_text.strip()
    if _NUMBER_RE.match(s):
        return float(s)
    if _NONFINITE_RE.match(s):
        kind = "NaN" if "nan" in s.lower() else "infinite"
        raise TeacherValueError(path, lineno, f"{column} is {kind} ({s!r}); every value must be a finite number")
    if not s:
        raise TeacherFormatError(path, lineno, f"{column} is empty")
    raise TeacherFormatError(path, lineno, f"{column}: {s!r} is not a number")


def _parse_rows(
    lines: Iterator[str], header_idx: int, joints: tuple[str, ...], path: str | os.PathLike[str]
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], list[int]]:
    """The data rows after the header (the rest of `lines`), parsed into float arrays chunk by
    chunk. Returns (t, q, [first row's line, last row's line])."""
    names = ("t",) + joints
    ncol = len(names)
    limits = [(JOINTS[j].lower_rad - LIMIT_SLACK_RAD, JOINTS[j].upper_rad + LIMIT_SLACK_RAD) for j in joints]
    chunks: list[npt.NDArray[np.float64]] = []
    buf = np.empty((_ROW_CHUNK, ncol))
    n_buf = n_rows = 0
    first_line = last_line = 0
    t_prev = t_first = step0 = math.nan
    for idx, raw in enumerate(lines, start=header_idx + 1):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue  # blank lines and comments are allowed between rows
        lineno = idx + 1
        if n_rows >= MAX_ROWS:
            raise TeacherFormatError(path, lineno, f"more than {MAX_ROWS} data rows (a few periods are enough; it is looped)")
        fields = s.split(",")
        if len(fields) < ncol:
            missing = ", ".join(names[len(fields):])
            raise TeacherColumnError(path, lineno, f"missing column: {len(fields)} values for {ncol} columns (no {missing})")
        if len(fields) > ncol:
            raise TeacherColumnError(path, lineno, f"extra column: {len(fields)} values for {ncol} columns ({', '.join(names)})")
        row = [_parse_number(f, c, lineno, path) for f, c in zip(fields, names)]
        t = row[0]
        if n_rows:
            if not t > t_prev:
                raise TeacherTimeError(path, lineno, f"time does not increase: t = {t:.9g} s after t = {t_prev:.9g} s")
            step = t - t_prev
            if math.isnan(step0):
                step0 = step
            elif abs(step - step0) > STEP_REL_TOL * step0 + STEP_ABS_TOL:
                raise TeacherTimeError(path, lineno, f"non-uniform time step: {step:.9g} s here, {step0:.9g} s at the start")
            elif abs((t - t_first) - n_rows * step0) > 0.5 * step0:
                # small per-step differences that add up to a lost or extra sample
                raise TeacherTimeError(path, lineno, f"time drifts off the uniform grid: t = {t:.9g} s, expected {t_first + n_rows * step0:.9g} s")
        else:
            t_first = t
            first_line = lineno
        for j, (v, (lo, hi)) in enumerate(zip(row[1:], limits)):
            if not lo <= v <= hi:
                spec = JOINTS[joints[j]]
                raise TeacherValueError(
                    path, lineno,
                    f"{joints[j]} = {v:.6g} rad is outside the joint's limits [{spec.lower_rad:.4f}, {spec.upper_rad:.4f}] rad",
                )
        t_prev = t
        buf[n_buf] = row
        n_buf += 1
        n_rows += 1
        last_line = lineno
        if n_buf == _ROW_CHUNK:
            chunks.append(buf)
            buf = np.empty((_ROW_CHUNK, ncol))
            n_buf = 0
    if n_rows < 2:
        raise TeacherPeriodError(path, last_line or header_idx + 1, f"too short: {n_rows} data row(s); a teacher needs at least {MIN_PERIODS:g} periods")
    chunks.append(buf[:n_buf])
    arr = np.concatenate(chunks) if len(chunks) > 1 else chunks[0]
    chunks.clear()   # (the joined copy alone from here: twice the rows at the peak, not three times)
    return np.ascontiguousarray(arr[:, 0]), np.ascontiguousarray(arr[:, 1:]), [first_line, last_line]


def _parse_period_value(value: str, lineno: int, path: str | os.PathLike[str]) -> float:
    s = value.strip()
    if s.endswith("s"):  # allow "0.625 s"
        s = s[:-1].strip()
    if not _NUMBER_RE.match(s):
        raise TeacherMetadataError(path, lineno, f"period: {value!r} is not a number of seconds")
    p = float(s)
    if not (p > 0.0 and math.isfinite(p)):
        raise TeacherMetadataError(path, lineno, f"period must be a positive number of seconds, not {value!r}")
    return p


def _check_period_fits(period: float, dt: float, duration: float, period_line: int | None, last_line: int, path: str | os.PathLike[str]) -> None:
    if period < MIN_SAMPLES_PER_PERIOD * dt:
        raise TeacherPeriodError(
            path, period_line or last_line,
            f"period {period:.4g} s is only {period / dt:.3g} samples of {dt:.4g} s; need at least {MIN_SAMPLES_PER_PERIOD}",
        )
    if duration < MIN_PERIODS * period * (1.0 - 1e-9):
        raise TeacherPeriodError(
            path, last_line,
            f"too short: the data end here after {duration:.4g} s = {duration / period:.3g} periods of {period:.4g} s; a teacher needs at least {MIN_PERIODS:g}",
        )


# ----------------------------------------------------------------------------------------- writer
def format_teacher(teacher: Teacher) -> str:
    """The file text for `teacher` (what write_teacher writes)."""
    out = [f"# format: {FORMAT_NAME}", f"# period: {teacher.period:.12g}"]
    meta = dict(teacher.metadata)
    for key in ("format", "period"):
        meta.pop(key, None)
    ordered = ["source"] + [k for k in meta if k != "source"]
    for key in ordered:
        if key not in meta:
            continue
        value = str(meta[key])
        if not _KEY_RE.match(f"{key}: x") or key != key.lower():
            raise ValueError(f"metadata key {key!r} must be lower-case letters, digits, '_', '.', '-'")
        if "\n" in value or "\r" in value:
            raise ValueError(f"metadata {key!r} must be one line")
        out.append(f"# {key}: {value}")
    out.append(",".join(("t",) + teacher.joints))
    # 9 decimals: below the controller's Q4.27 resolution (7.5e-9 rad) and exact for ms steps.
    for ti, row in zip(teacher.t, teacher.q):
        out.append(",".join([f"{ti:.9f}"] + [f"{v:.9f}" for v in row]))
    return "\n".join(out) + "\n"


def write_teacher(path: str | os.PathLike[str], teacher: Teacher) -> None:
    """Validate `teacher` by reading back its text, then write it atomically (temp + rename).

    Raises TeacherFileError (naming `path`) if the reader would reject the result; nothing is
    written then. The parent folder is created if needed.
    """
    text = format_teacher(teacher)
    parse_teacher(text, path)  # the same rules as every reader: never write a file it rejects
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    atomic.write_text(path, text)


# -------------------------------------------------------------------------------------------- CLI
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
