"""The golden runner's artefacts: its trace file, its recorded inputs, and the runs that make them."""
from __future__ import annotations

import re
import struct
import subprocess
from dataclasses import dataclass
from pathlib import Path

from tests.cross import cross

TRACE_MAGIC = 0x54475043  # "CPGT"
TRACE_VERSION = 1
STATUS_WORDS = 14
STATUS_FIELDS = ("rc", "mode", "stage", "teacher_needed", "omega_q16", "period_q16", "h_q27", "tau1_q27",
                 "k_q27", "err_q27", "ticks", "cycles", "overflow", "missed")
CALIBRATION_PAIRS = 8  # GOLDEN_CALIBRATION_PAIRS in golden_runner.h
MODE_LEARNING, MODE_LOCKED, MODE_FREE = 1, 2, 3
HOST_TIMEOUT_S = 120.0


@dataclass
class Trace:
    n_joints: int
    learn_ticks: int
    free_ticks: int
    out: list[list[int]]  # per tick, n_joints Q4.27 outputs
    status: list[dict[str, int]]  # per tick


def read_trace(path: Path) -> Trace:
    raw = path.read_bytes()
    if len(raw) < 20:
        raise ValueError(f"{path}: {len(raw)} bytes, shorter than the trace header")
    magic, version, n, learn, free = struct.unpack_from("<5I", raw, 0)
    if magic != TRACE_MAGIC or version != TRACE_VERSION:
        raise ValueError(f"{path}: not a version-{TRACE_VERSION} golden trace")
    per_tick = n + STATUS_WORDS
    body = raw[20:]
    if len(body) != 4 * per_tick * (learn + free):
        raise ValueError(f"{path}: {len(body)} body bytes, expected {4 * per_tick * (learn + free)}")
    words = struct.unpack(f"<{len(body) // 4}i", body)
    outs, stats = [], []
    for t in range(learn + free):
        w = words[t * per_tick:(t + 1) * per_tick]
        outs.append(list(w[:n]))
        stats.append(dict(zip(STATUS_FIELDS, w[n:])))
    return Trace(n, learn, free, outs, stats)


@dataclass
class Vectors:
    names: list[str]
    teach_pos: list[int]  # tick-major, 1e-4 rad/LSB
    lim_lo_q27: list[int]
    lim_hi_q27: list[int]
    learn_ticks: int
    free_ticks: int


def _ints(text: str, name: str) -> list[int]:
    m = re.search(rf"{name}\[\d+\] = \{{(.*?)\}};", text, re.S)
    if not m:
        raise ValueError(f"no array {name}")
    return [int(x) for x in m.group(1).replace("\n", " ").split(",") if x.strip()]


def read_vectors(path: Path) -> Vectors:
    text = path.read_text()
    names = re.search(r"/\* joints: (.*?) \*/", text).group(1).split()  # type: ignore[union-attr]
    m = re.search(r"const golden_vectors_t golden_vectors = \{\s*(\d+), (\d+), (\d+)u, (\d+)u,", text)
    if not m:
        raise ValueError(f"{path}: no golden_vectors initialiser")
    return Vectors(names, _ints(text, "teach_pos"), _ints(text, "lim_lo_q27"), _ints(text, "lim_hi_q27"),
                   int(m.group(3)), int(m.group(4)))


def pos_bus_to_q27(raw: int) -> int:
    """Exactly rounded raw * 1e-4 rad in Q4.27: floor(raw * 2^27 / 10^4 + 1/2) in integers."""
    return (raw * (1 << 27) * 2 + 10000) // 20000


def vectors_file(n_joints: int) -> Path:
    return cross.BUILD / "golden-vectors" / f"vectors_{n_joints}j.c"


def run_host(n_joints: int, workdir: Path) -> tuple[subprocess.CompletedProcess[str], Path]:
    exe = cross.HOST_GOLDEN / f"golden_{n_joints}j"
    workdir.mkdir(parents=True, exist_ok=True)
    trace = workdir / "golden_trace.bin"
    r = subprocess.run([str(exe), str(trace)], capture_output=True, text=True, timeout=HOST_TIMEOUT_S)
    return r, trace
