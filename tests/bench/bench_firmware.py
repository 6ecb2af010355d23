"""Benchmark of the fixed-point controller tick (firmware/core) beside the double-precision
C++/Eigen reference model doing the same work (tests/reference/cpg_ref.cpp).

Work: the default configuration (20 ms tick, 20 oscillator sub-steps of 1 ms, 4 harmonics),
a 4.5 Hz walking-like teacher on 6 or 22 joints;
  learn - the first 1000 ticks after cpg_learn (frequency adaptation + readout LMS),
  free  - 2000 free-running ticks after learning finished.
Figures: instructions per tick from `valgrind --tool=callgrind --toggle-collect=bench_tick`
(deterministic: only the measured ticks are counted), and ns per tick on this host (the
minimum of 5 native runs; the machine is shared, so these vary).

    python -m tests.bench bench_firmware
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from sim.base.core import CORE, ROOT, STRICT, core_sources
from tests.bench.common import report

OUT = ROOT / "build" / "bench" / "firmware"
FW_TESTS = ROOT / "tests" / "firmware"
REF = ROOT / "tests" / "reference"
EIGEN = Path("/usr/include/eigen3")
TICKS = {"learn": 1000, "free": 2000}
REPEAT = 5


def _sh(cmd: list[str], timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def _build(name: str, cmd_tail: list[str], compiler: str) -> Path:
    OUT.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{name}-", dir=OUT)
    os.close(fd)
    r = _sh([compiler, *cmd_tail, "-o", tmp])
    if r.returncode != 0:
        os.unlink(tmp)
        raise RuntimeError(f"bench_firmware: building {name} failed:\n{r.stderr}")
    exe = OUT / name
    os.replace(tmp, exe)
    return exe


def build_drivers() -> tuple[Path, Path]:
    srcs = [str(s) for s in core_sources()]
    # same code generation flags as the host library (-O2); the driver is test code, so the
    # warning set is -Wall -Wextra (the core's strict build is checked by tests/firmware)
    ctrl = _build("ctrl_bench", ["-std=c99", "-Wall", "-Wextra", "-Werror", "-O2", "-g", "-I", str(CORE), "-I", str(FW_TESTS),
                                 *srcs, str(FW_TESTS / "bench_driver.c"), "-lm"], "cc")
    objdir = Path(tempfile.mkdtemp(prefix=".refobj-", dir=OUT))
    try:
        objs = []
        for s in srcs:  # the core in C (the reference driver checks configs with cpg_init)
            o = objdir / (Path(s).stem + ".o")
            r = _sh(["cc", *STRICT, "-O2", "-I", str(CORE), "-c", s, "-o", str(o)])
            if r.returncode != 0:
                raise RuntimeError(r.stderr)
            objs.append(str(o))
        ref = _build("ref_bench", ["-std=c++17", "-O2", "-g", "-I", str(CORE), "-I", str(FW_TESTS), "-I", str(REF),
                                   "-I", str(EIGEN), str(REF / "cpg_ref.cpp"), str(REF / "ref_driver.cpp"), *objs, "-lm"],
                     "g++")
    finally:
        shutil.rmtree(objdir, ignore_errors=True)
    return ctrl, ref


def ns_per_tick(exe: Path, joints: int, phase: str) -> float:
    best = float("inf")
    for _ in range(REPEAT):
        r = _sh([str(exe), str(joints), phase, str(TICKS[phase])], timeout=300)
        if r.returncode != 0:
            raise RuntimeError(f"{exe.name} {joints} {phase}: {r.stderr.strip()}")
        m = re.search(r"ns_per_tick ([0-9.]+)", r.stdout)
        assert m, r.stdout
        best = min(best, float(m.group(1)))
    return best


def instr_per_tick(exe: Path, joints: int, phase: str) -> int:
    fd, out = tempfile.mkstemp(prefix=".cg-", dir=OUT)
    os.close(fd)
    try:
        r = _sh(["valgrind", "--tool=callgrind", "--toggle-collect=bench_tick", f"--callgrind-out-file={out}",
                 str(exe), str(joints), phase, str(TICKS[phase])], timeout=900)
        if r.returncode != 0:
            raise RuntimeError(f"callgrind {exe.name} {joints} {phase}: {r.stderr[-2000:]}")
        text = Path(out).read_text()
        m = re.search(r"^(?:summary|totals):\s*(\d+)", text, re.M)
        assert m, "no totals in the callgrind output"
        return round(int(m.group(1)) / TICKS[phase])
    finally:
        os.unlink(out)


def main() -> int:
    if shutil.which("valgrind") is None:
        print("bench_firmware: valgrind is not installed (apt-get install valgrind)", file=sys.stderr)
        return 1
    try:
        ctrl, ref = build_drivers()
        for joints in (6, 22):
            for phase in ("learn", "free"):
                tag = f"{joints}j_{phase}"
                report(f"ctrl_instr_{tag}", instr_per_tick(ctrl, joints, phase), "instr")
                report(f"ref_instr_{tag}", instr_per_tick(ref, joints, phase), "instr")
                report(f"ctrl_ns_{tag}", ns_per_tick(ctrl, joints, phase), "ns")
                report(f"ref_ns_{tag}", ns_per_tick(ref, joints, phase), "ns")
    except (RuntimeError, subprocess.TimeoutExpired) as e:
        print(f"bench_firmware: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
