"""The heading reflex (firmware/core/hdg.c) computes bit for bit the same on the Cortex-M4F and
the Cortex-M0 (through the port's __aeabi_lmul) as the host build: hdg_bench.elf runs 3000 ticks
of a pseudo-random yaw rate with stale samples under QEMU, and its outputs' sum, final heading and
output equal the same sequence run through the cffi module of the core."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.bench.bench_cross import hdg_reference
from tests.cross import cross


@pytest.mark.parametrize("target", cross.TARGETS)
def test_hdg_on_target_equals_host(built: dict[str, Path], target: str, tmp_path: Path) -> None:
    r = cross.run_qemu(target, built[target] / "hdg_bench.elf", tmp_path)
    assert r.returncode == 0, r.stdout[-500:]
    m = re.search(r"hdg: (.*)", r.stdout)
    assert m, r.stdout[-500:]
    got = {k: int(v) for k, v in re.findall(r"(\w+)=(-?\d+)", m.group(1))}
    want = hdg_reference()
    assert got == want
    assert want["u_q27"] != 0 and want["psi_q27"] != 0  # the run did something
