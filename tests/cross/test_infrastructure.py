"""The Cortex-M infrastructure without the controller: start-up, semihosting, faults, the plugin.

selftest.elf (firmware/port/cortex-m/selftest/) checks .data/.bss/stack painting/FPU itself and
exits 0; these tests check what it cannot see from inside: the exit status really propagates,
a fault ends the run (no hang), a file written through semihosting arrives, and the plugin counts
exactly the instructions of a loop whose length is known.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from tests.cross import cross


@pytest.mark.parametrize("target", cross.TARGETS)
def test_selftest_passes_and_writes_a_file(built_infra: dict[str, Path], target: str, tmp_path: Path) -> None:
    r = cross.run_qemu(target, built_infra[target] / "selftest.elf", tmp_path, "selftest")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "selftest: ok" in r.stdout
    assert (tmp_path / "selftest.out").read_bytes() == b"cpgwalk selftest\n"


@pytest.mark.parametrize("target", cross.TARGETS)
@pytest.mark.parametrize("status", [1, 42, 200])
def test_exit_status_propagates(built_infra: dict[str, Path], target: str, status: int, tmp_path: Path) -> None:
    r = cross.run_qemu(target, built_infra[target] / "selftest.elf", tmp_path, f"selftest exit {status}")
    assert r.returncode == status


@pytest.mark.parametrize("target", cross.TARGETS)
def test_fault_ends_the_run_with_the_fault_status(built_infra: dict[str, Path], target: str, tmp_path: Path) -> None:
    r = cross.run_qemu(target, built_infra[target] / "selftest.elf", tmp_path, "selftest fault", timeout=60)
    assert r.returncode == 0x7E  # CM_EXIT_FAULT
    assert "unhandled exception 3" in r.stdout  # HardFault (UDF escalates on both cores)


@pytest.mark.parametrize("target", cross.TARGETS)
def test_vector_table_at_zero(built_infra: dict[str, Path], target: str) -> None:
    elf = built_infra[target] / "selftest.elf"
    syms = cross.symbol_addresses(elf)
    assert syms["cm_vector_table"] == 0
    data = elf_bytes_at(elf, 0, 8)
    sp, reset = int.from_bytes(data[:4], "little"), int.from_bytes(data[4:], "little")
    assert sp == syms["__stack_top"] and sp % 8 == 0
    assert reset == syms["Reset_Handler"] | 1  # Thumb bit set, as the core requires


@pytest.mark.parametrize("target", cross.TARGETS)
def test_plugin_counts_a_known_loop_exactly(built_infra: dict[str, Path], target: str, tmp_path: Path) -> None:
    """spin(n) executes 2n+1 instructions; everything else between the markers is fixed, so the
    count must grow by exactly 2 per extra pass."""
    counts = {}
    for n in (1, 17, 5000):
        r = cross.run_qemu(target, built_infra[target] / "selftest.elf", tmp_path / str(n), f"selftest spin {n}", count=True)
        assert r.returncode == 0
        assert r.counts is not None and len(r.counts) == 1
        counts[n] = r.counts[0]
        assert r.total_insns is not None and r.total_insns > counts[n]
    assert counts[17] - counts[1] == 2 * 16
    assert counts[5000] - counts[1] == 2 * 4999
    overhead = counts[1] - 3
    assert 0 < overhead < 16  # the marker bodies and the call: a handful of instructions


def elf_bytes_at(elf: Path, addr: int, n: int) -> bytes:
    """n bytes of the loadable image at a virtual address (from the ELF program headers)."""
    import struct

    raw = elf.read_bytes()
    assert raw[:4] == b"\x7fELF" and raw[4] == 1 and raw[5] == 1  # ELF32, little-endian
    phoff, = struct.unpack_from("<I", raw, 28)
    phentsize, phnum = struct.unpack_from("<HH", raw, 42)
    for i in range(phnum):
        p_type, p_offset, p_vaddr, p_paddr, p_filesz = struct.unpack_from("<IIIII", raw, phoff + i * phentsize)
        if p_type == 1 and p_paddr <= addr and addr + n <= p_paddr + p_filesz:
            off = p_offset + addr - p_paddr
            return raw[off:off + n]
    raise AssertionError(f"{elf}: nothing loaded at {addr:#x}")


def _xorshift64star(state: int):
    mask = (1 << 64) - 1
    while True:
        state ^= state >> 12
        state ^= (state << 25) & mask
        state ^= state >> 27
        yield (state * 0x2545F4914F6CDD1D) & mask


def _s64(u: int) -> int:
    return u - (1 << 64) if u >> 63 else u


def _s32(u: int) -> int:
    u &= (1 << 32) - 1
    return u - (1 << 32) if u >> 31 else u


@pytest.mark.parametrize("target", cross.TARGETS)
def test_64bit_multiply_is_exact(built_infra: dict[str, Path], target: str, tmp_path: Path) -> None:
    """The products of edge cases and 4096 pseudo-random pairs (full 64-bit and int32 x int32, the
    core's case), computed on the target - on the M0 by the port's __aeabi_lmul - equal Python's."""
    import struct

    elf = built_infra[target] / "selftest.elf"
    if target == "cortex-m0":
        assert "__aeabi_lmul" in cross.symbol_names(elf) and "__muldi3" not in cross.symbol_names(elf)
    r = cross.run_qemu(target, elf, tmp_path, "selftest lmul")
    assert r.returncode == 0
    got = struct.unpack(f"<{len((tmp_path / 'lmul.out').read_bytes()) // 8}Q", (tmp_path / "lmul.out").read_bytes())
    edges = [0, 1, -1, 2, 2**31 - 1, -2**31, 2**32 - 1, 2**63 - 1, -2**63, 0x10000, -0x10000, 0x7FFF8000]
    rng = _xorshift64star(0x9E3779B97F4A7C15)
    pairs = [(a, b) for a in edges for b in edges]
    pairs += [(_s64(next(rng)), _s64(next(rng))) for _ in range(2048)]
    pairs += [(_s32(next(rng)), _s32(next(rng))) for _ in range(2048)]
    want = [(a * b) & ((1 << 64) - 1) for a, b in pairs]
    assert len(got) == len(want)
    bad = [(i, pairs[i]) for i in range(len(want)) if got[i] != want[i]]
    assert not bad, f"{len(bad)} wrong products, first {bad[:3]}"


@pytest.mark.parametrize("target", cross.TARGETS)
def test_board_firmware_runs_in_real_time_mode(built: dict[str, Path], target: str, tmp_path: Path) -> None:
    """controller_qemu.elf is the board firmware (main loop, SysTick time base, CAN rings, the
    application producing SYNC) with a stand-in bus: 25 ticks with consecutive SYNC counters, 22
    servo targets each, and the timer advancing at the tick rate, or a non-zero exit."""
    r = cross.run_qemu(target, built[target] / "controller_qemu.elf", tmp_path, timeout=120)
    assert r.returncode == 0, r.stdout
    log = cross.log_values(r.stdout)
    assert log["syncs"] == "25" and log["servo_cmds"] == str(25 * 22) and log["bad_frames"] == "0"
