"""The benchmark-only double-precision CPG (firmware/port/cortex-m/bench/cpg_double.c) is the same
algorithm as the fixed-point core: over the whole adaptation stage of the 6-joint golden run its
frequency state h = dt/tau1 follows the fixed-point controller's within 1e-3 (relative), through
the teacher-period seed and the adaptation. And, using only + - * / and sqrt, it gives the same
bits on the targets as on the host."""
from __future__ import annotations

import struct
import subprocess
from pathlib import Path

import pytest

from tests.cross import cross, golden


def read_double_trace(path: Path) -> tuple[int, list[list[float]], list[float], list[int]]:
    raw = path.read_bytes()
    magic, version, n, learn, free = struct.unpack_from("<5I", raw, 0)
    assert magic == 0x44475043 and version == 1
    per = 8 * (n + 1) + 4
    assert len(raw) == 20 + per * (learn + free)
    outs, hs, modes = [], [], []
    for t in range(learn + free):
        off = 20 + t * per
        vals = struct.unpack_from(f"<{n + 1}d", raw, off)
        outs.append(list(vals[:n]))
        hs.append(vals[n])
        modes.append(struct.unpack_from("<I", raw, off + 8 * (n + 1))[0])
    return n, outs, hs, modes


@pytest.fixture(scope="module")
def host_traces(built: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("double")
    for exe, name in (("golden_6j", "fixed.bin"), ("double_6j", "double.bin")):
        r = subprocess.run([str(cross.HOST_GOLDEN / exe), str(d / name)], capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stdout + r.stderr
    return d / "fixed.bin", d / "double.bin"


def test_double_port_tracks_the_fixed_point_core(host_traces: tuple[Path, Path]) -> None:
    fixed = golden.read_trace(host_traces[0])
    _, _, h_double, modes = read_double_trace(host_traces[1])
    adapt = [t for t, s in enumerate(fixed.status) if s["mode"] == golden.MODE_LEARNING and s["stage"] == 1]
    assert len(adapt) > 500
    worst = max(abs(fixed.status[t]["h_q27"] / 2**27 - h_double[t]) / (fixed.status[t]["h_q27"] / 2**27) for t in adapt)
    assert worst < 1e-3, f"h differs by up to {worst:.2e} (relative) during adaptation"
    # h really moved (seed + adaptation), so the agreement is not two constants
    h0, hmax = h_double[0], max(h_double[t] for t in adapt)
    assert hmax > 2 * h0
    assert modes[fixed.learn_ticks] == golden.MODE_FREE and modes[0] == golden.MODE_LEARNING


@pytest.mark.parametrize("target", cross.TARGETS)
def test_double_port_is_bit_identical_on_the_targets(built: dict[str, Path], host_traces: tuple[Path, Path],
                                                     target: str, tmp_path: Path) -> None:
    r = cross.run_qemu(target, built[target] / "double_6j.elf", tmp_path)
    assert r.returncode == 0, r.stdout
    assert (tmp_path / "golden_trace.bin").read_bytes() == host_traces[1].read_bytes()
