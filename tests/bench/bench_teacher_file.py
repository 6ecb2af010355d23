"""Reading a large teacher file: peak memory and time per row.

    .venv/bin/python -m tests.bench bench_teacher_file

The file: 22 joints sampled at 1 ms for 200 s (200 000 rows, about 46 MB of text, within the
reader's 64 MiB bound), written once into a temporary folder. Peak memory is what tracemalloc sees
during read_teacher (Python and numpy allocations: the bytes read, the decoded text, the row
arrays, the period estimate); the time is the wall time of one read.

  teacher_read_peak_mb          MB at the peak
  teacher_read_peak_per_file    the peak over the file's size (measured 4.7; the list-per-row reader
                                before issue 11, with today's period estimate: 8.9)
  teacher_read_us_per_row       wall time per row
"""
from __future__ import annotations

import math
import tempfile
import time
import tracemalloc
from pathlib import Path

from tests.bench.common import report

ROWS = 200_000
DT = 0.001
PERIOD = 0.25


def _write(path: Path) -> None:
    from teachers.nao_joints import JOINT_NAMES, JOINTS
    mids = [(JOINTS[j].lower_rad + JOINTS[j].upper_rad) / 2 for j in JOINT_NAMES]
    amps = [0.2 * (JOINTS[j].upper_rad - JOINTS[j].lower_rad) / 2 for j in JOINT_NAMES]
    with open(path, "w") as fh:
        fh.write(f"# period: {PERIOD}\n# source: bench_teacher_file, 22 joints at 1 ms\n")
        fh.write(",".join(("t", *JOINT_NAMES)) + "\n")
        for k in range(ROWS):
            s = math.sin(2 * math.pi * k * DT / PERIOD)
            fh.write(f"{k * DT:.3f}," + ",".join(f"{m + a * s:.6f}" for m, a in zip(mids, amps)) + "\n")


def main() -> int:
    from teachers.teacher_file import read_teacher
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "big.csv"
        _write(p)
        size = p.stat().st_size
        tracemalloc.start()
        try:
            t0 = time.perf_counter()
            tch = read_teacher(p)
            wall = time.perf_counter() - t0
            peak = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
        assert tch.n_samples == ROWS
        t0 = time.perf_counter()
        read_teacher(p)                      # again without tracemalloc's overhead, for the time
        wall = min(wall, time.perf_counter() - t0)
    report("teacher_read_peak_mb", round(peak / 1e6, 1), f"MB (file {size / 1e6:.1f} MB, {ROWS} rows x 22 joints)")
    report("teacher_read_peak_per_file", round(peak / size, 2), "x the file's size")
    report("teacher_read_us_per_row", round(wall / ROWS * 1e6, 2), "us/row")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
