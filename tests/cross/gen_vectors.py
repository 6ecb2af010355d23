"""Generate the golden runner's recorded input sequence as a C array
(firmware/port/cortex-m/golden/golden_vectors.h).

    python -m tests.cross.gen_vectors --out-dir build/firmware/golden-vectors
        (the recordings the Cortex-M images carry: RECORDINGS below; what tests/cross runs)
    python -m tests.cross.gen_vectors --teacher FILE.csv --joints 6|22 --learn-ticks N \
        --free-ticks M --tick-ms 20 --out vectors_6j.c

It lives on the test side, not in firmware/: the firmware builds with make and a compiler only,
and `make -C firmware TARGET=cortex-m0 cm-golden` links what this wrote. With --out-dir it writes
the teacher (teachers.make_synthetic) and the vectors of every recording, and leaves a file
untouched when its contents would not change (so make rebuilds nothing).

The teacher is a project teacher file (teachers/README.md, read with teachers.teacher_file), sampled
once per controller tick: the file's step must equal the tick. Each sample is quantised to the bus's
position unit (1e-4 rad/LSB, int16, firmware/CONTRACT.md), exactly what a teacher node would put on CAN, so the
firmware sees the same integers on every target. With --joints 22 the teacher's joints are kept and
the other NAO joints get a small deterministic periodic motion of the same gait phase (arms swinging
against the legs, a little head and hip-roll sway), inside their joint limits; the teacher must have
the gait period in its metadata (`# period:`). The joints' limits (teachers/nao_joints.py) go along
in Q4.27, so the controller clamps to the real NAO's limits.

The output is written atomically (temporary file, then rename).
"""
from __future__ import annotations

import argparse
import contextlib
import io
import math
import os
import sys
import tempfile
from pathlib import Path

from teachers import make_synthetic
from teachers.nao_joints import JOINT_NAMES, JOINTS
from teachers.teacher_file import TeacherFileError, read_teacher

POS_LSB_RAD = 1e-4
INT16_MIN, INT16_MAX = -32768, 32767
LAYOUT_TWO_LAYER = 0
# The teacher: the project's synthetic walking teacher, one sample per 20 ms tick, 121 s.
TEACHER_FILE = "teacher_walk6.csv"
TEACHER_ARGS = ["--dt", "0.02", "--duration", "121"]
TICK_MS = 20.0
# Recorded input sequences: joints -> (teacher ticks (learning), free-running ticks).
# 6 joints: 120 s of teacher (the core's acceptance run switches the teacher off within 120 s),
# then 30 s free; 22 joints: 50 s + 10 s (the micro:bit's 256 KiB flash holds 2 bytes a sample).
RECORDINGS = {6: (6000, 1500), 22: (2500, 500)}


def extra_joint_angle(name: str, t: float, period: float, index: int) -> float:
    """Motion of a joint the teacher does not have: mid-posture offset + 2 harmonics of the gait
    phase, amplitude 6 % of the joint's range (at most 0.15 rad). Left/right arms swing half a
    period apart; everything else has a per-joint phase. Deterministic; limits are kept."""
    spec = JOINTS[name]
    lo, hi = spec.lower_rad, spec.upper_rad
    span = hi - lo
    amp = min(0.06 * span, 0.15)
    centre = lo + 0.5 * span
    # keep the offset + swing inside the limits with a margin of 10 % of the range
    centre = min(max(centre, lo + 0.1 * span + 1.3 * amp), hi - 0.1 * span - 1.3 * amp)
    lag = 0.5 if name.startswith("r") else 0.0
    phi = 2 * math.pi * (t / period - lag) + 0.37 * index
    return centre + amp * math.cos(phi) + 0.3 * amp * math.cos(2 * phi + 0.8)


def q27(x: float) -> int:
    """rad -> Q4.27 (round to nearest), as fix.h stores it."""
    return int(round(x * (1 << 27)))


def quantise(x: float, where: str) -> int:
    q = int(round(x / POS_LSB_RAD))
    if not INT16_MIN <= q <= INT16_MAX:
        raise ValueError(f"{where}: {x:.6g} rad does not fit the int16 bus unit (1e-4 rad/LSB)")
    return q


def build(teacher_path: str, n_joints: int, learn_ticks: int, free_ticks: int, tick_s: float) -> tuple[list[str], list[list[int]], str]:
    teacher = read_teacher(teacher_path)
    if abs(teacher.dt - tick_s) > 1e-9 * max(1.0, tick_s):
        raise ValueError(f"{teacher_path}: sample step {teacher.dt:g} s differs from the tick {tick_s:g} s")
    if teacher.n_samples < learn_ticks:
        raise ValueError(f"{teacher_path}: {teacher.n_samples} samples, need {learn_ticks} (one per learning tick)")
    names = list(teacher.joints)
    if n_joints < len(names):
        names = names[:n_joints]
    elif n_joints > len(names):
        extra = [j for j in JOINT_NAMES if j not in names]
        if n_joints - len(names) > len(extra):
            raise ValueError(f"--joints {n_joints}: the NAO has only {len(JOINT_NAMES)} joints")
        names += extra[: n_joints - len(names)]
    rows: list[list[int]] = []
    for k in range(learn_ticks):
        t = float(teacher.t[k])
        row = []
        for j, name in enumerate(names):
            if name in teacher.joints:
                x = float(teacher.column(name)[k])
            else:
                x = extra_joint_angle(name, t, teacher.period, j)
            row.append(quantise(x, f"{teacher_path}: sample {k}, joint {name}"))
        rows.append(row)
    source = f"{Path(teacher_path).name} ({teacher.source}); {len(names)} joints: {' '.join(names)}"
    return names, rows, source


def c_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def render(names: list[str], rows: list[list[int]], free_ticks: int, source: str) -> str:
    n = len(names)
    lo = ", ".join(str(q27(JOINTS[j].lower_rad)) for j in names)
    hi = ", ".join(str(q27(JOINTS[j].upper_rad)) for j in names)
    out = [
        "/* Generated by tests/cross/gen_vectors.py - do not edit. */",
        '#include "golden_vectors.h"',
        "",
        f"/* joints: {' '.join(names)} */",
        f"static const int16_t teach_pos[{len(rows) * n}] = {{",
    ]
    flat = [v for r in rows for v in r]
    for i in range(0, len(flat), 16):
        out.append("    " + ", ".join(str(v) for v in flat[i:i + 16]) + ",")
    out += [
        "};",
        "",
        "/* the NAO's joint limits (teachers/nao_joints.py), rad in Q4.27 */",
        f"static const int32_t lim_lo_q27[{n}] = {{{lo}}};",
        f"static const int32_t lim_hi_q27[{n}] = {{{hi}}};",
        "",
        "const golden_vectors_t golden_vectors = {",
        f"    {n}, {LAYOUT_TWO_LAYER}, {len(rows)}u, {free_ticks}u, teach_pos, lim_lo_q27, lim_hi_q27,",
        f"    {c_string(source)},",
        "};",
        "",
    ]
    return "\n".join(out)


def write_atomic(path: str, text: str) -> None:
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".vectors-", dir=d)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def write_if_changed(path: Path, data: bytes) -> bool:
    """Atomically replace path with data unless it holds exactly that already; True if written."""
    if path.exists() and path.read_bytes() == data:
        return False
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}-", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise
    return True


def make_all(out_dir: Path) -> list[Path]:
    """The teacher and every recording's vectors in out_dir; returns the files it (re)wrote."""
    written = []
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp) / TEACHER_FILE
        with contextlib.redirect_stdout(io.StringIO()):
            rc = make_synthetic.main(["--out", str(t), *TEACHER_ARGS])
        if rc != 0:
            raise ValueError(f"teachers.make_synthetic {' '.join(TEACHER_ARGS)} failed (status {rc})")
        teacher = out_dir / TEACHER_FILE
        if write_if_changed(teacher, t.read_bytes()):
            written.append(teacher)
    for n, (learn, free) in RECORDINGS.items():
        names, rows, source = build(str(teacher), n, learn, free, TICK_MS / 1000.0)
        out = out_dir / f"vectors_{n}j.c"
        if write_if_changed(out, render(names, rows, free, source).encode()):
            written.append(out)
    return written


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.cross.gen_vectors", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out-dir", type=Path, help="write the teacher and all RECORDINGS here (and nothing else)")
    ap.add_argument("--teacher", help="teacher CSV (teachers/README.md)")
    ap.add_argument("--joints", type=int, help="joints of the controller (1..22)")
    ap.add_argument("--learn-ticks", type=int, help="ticks with a teacher sample")
    ap.add_argument("--free-ticks", type=int, help="free-running ticks after them")
    ap.add_argument("--tick-ms", type=float, default=20.0, help="controller tick (default 20 ms)")
    ap.add_argument("--out", help="C file to write")
    a = ap.parse_args(argv)
    if a.out_dir is not None:
        try:
            written = make_all(a.out_dir)
        except (TeacherFileError, ValueError) as exc:
            print(f"gen_vectors: {exc}", file=sys.stderr)
            return 2
        except OSError as exc:
            print(f"gen_vectors: cannot write in {a.out_dir}: {exc.strerror or exc}", file=sys.stderr)
            return 1
        print(f"gen_vectors: {a.out_dir}: {len(written)} file(s) written, the others were current")
        return 0
    if None in (a.teacher, a.joints, a.learn_ticks, a.free_ticks, a.out):
        print("gen_vectors: give --out-dir, or --teacher, --joints, --learn-ticks, --free-ticks and --out",
              file=sys.stderr)
        return 2
    if not 1 <= a.joints <= len(JOINT_NAMES):
        print(f"gen_vectors: --joints {a.joints} not in 1..{len(JOINT_NAMES)}", file=sys.stderr)
        return 2
    if a.learn_ticks < 1 or a.free_ticks < 0:
        print("gen_vectors: --learn-ticks must be >= 1 and --free-ticks >= 0", file=sys.stderr)
        return 2
    try:
        names, rows, source = build(a.teacher, a.joints, a.learn_ticks, a.free_ticks, a.tick_ms / 1000.0)
        write_atomic(a.out, render(names, rows, a.free_ticks, source))
    except (TeacherFileError, ValueError) as exc:
        print(f"gen_vectors: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"gen_vectors: cannot write {a.out}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    print(f"gen_vectors: wrote {a.out}: {len(names)} joints, {len(rows)} learning + {a.free_ticks} free ticks")
    return 0


if __name__ == "__main__":
    sys.exit(main())
