"""The benchmark-only double-precision CPG (firmware/port/cortex-m/bench/cpg_double.c) against the
fixed-point core, in the two stages it ports (cpg_double.h): over the whole adaptation stage of the
6-joint golden run its frequency state h = dt/tau1 follows the fixed-point controller's within
1e-3 (relative), through the teacher-period seed and the adaptation; free running keeps h and the
readout and repeats with one period. And, using only + - * / and sqrt, it gives the same bits on
the targets as on the host."""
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


def _periods(x: list[float], dt: float) -> list[float]:
    """Times between upward crossings of the mean (linear interpolation), s."""
    m = sum(x) / len(x)
    t = [k + (m - x[k]) / (x[k + 1] - x[k]) for k in range(len(x) - 1) if x[k] < m <= x[k + 1]]
    return [(b - a) * dt for a, b in zip(t, t[1:])]


def test_double_port_free_running_stage(host_traces: tuple[Path, Path]) -> None:
    """The other stage it ports, free running (cpg_double.h): the generator is no longer adapted
    (h frozen at its value at the switch), the readout carries on where learning left it (no step
    larger than learning's own per-tick steps), and the outputs repeat with one period, inside the
    joint limits of the recording."""
    fixed = golden.read_trace(host_traces[0])
    n, outs, h, modes = read_double_trace(host_traces[1])
    k = fixed.learn_ticks
    assert modes[k - 1] == golden.MODE_LEARNING and all(m == golden.MODE_FREE for m in modes[k:])
    assert all(x == h[k - 1] for x in h[k:]), "h moved while free running"
    assert h[k - 1] != h[0]
    vec = golden.read_vectors(golden.vectors_file(n))
    means = []
    for j in range(n):
        col = [o[j] for o in outs]
        learn_step = max(abs(b - a) for a, b in zip(col[k - 200:k - 1], col[k - 199:k]))
        assert abs(col[k] - col[k - 1]) <= learn_step, f"joint {j}: the readout jumps at the switch"
        per = _periods(col[k:], 0.02)  # 20 ms samples: a crossing is placed to within ~1/30 period
        assert len(per) > 40
        means.append(sum(per) / len(per))
        assert max(abs(p - means[-1]) for p in per) < 0.05 * means[-1], f"joint {j}: periods {min(per)}..{max(per)} s"
        lo, hi = vec.lim_lo_q27[j] / 2**27, vec.lim_hi_q27[j] / 2**27
        assert all(lo <= x <= hi for x in col[k:])
    # one generator drives every readout: one period
    assert max(means) - min(means) < 0.002 * min(means), f"free periods per joint {means}"
