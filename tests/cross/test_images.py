"""Checks on the Cortex-M images themselves (issue 6, item 4): no floating-point helper in the M0
controller, no heap anywhere, no FPU instruction in the controller on the M4F, the per-function
stack limit enforced by the build, and the whole-program stack bound against the reserved stack and
against what a run really used (stack painting under QEMU)."""
from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

from tests.cross import cross, stack

FLOAT_HELPER = re.compile(
    r"^(__aeabi_[fd]\w*"  # the run-time ABI's float/double helpers (AEABI section 4.1.2)
    r"|__(add|sub|mul|div|neg|cmp|eq|ne|lt|le|gt|ge|unord)[sd]f[23]"  # libgcc's own names for them
    r"|__(float|fix|fixuns)\w*[sd]f\w*|__(extend|trunc)[sd]f[sd]f2)$")
HEAP = re.compile(r"^_?(malloc|free|calloc|realloc|sbrk|_sbrk|_malloc_r|_free_r|_calloc_r|_realloc_r|_sbrk_r)$")
GOLDEN_IMAGES = [f"golden_{n}j.elf" for n in cross.JOINTS]
CONTROLLER_IMAGES = ["controller.elf", "app_6j.elf", *GOLDEN_IMAGES]  # controller.elf: the board firmware


def config(target: str) -> dict[str, str]:
    r = subprocess.run(["make", "-s", "-C", str(cross.FIRMWARE), "-f", "port/cortex-m/cortex-m.mk", f"TARGET={target}",
                        "cm-print-config"], capture_output=True, text=True, check=True, timeout=60)
    return dict(line.split("=", 1) for line in r.stdout.splitlines() if "=" in line)


@pytest.mark.parametrize("image", CONTROLLER_IMAGES)
def test_m0_controller_references_no_float_helper(built: dict[str, Path], image: str) -> None:
    names = cross.symbol_names(built["cortex-m0"] / image)
    bad = sorted(n for n in names if FLOAT_HELPER.match(n))
    assert not bad, f"cortex-m0 {image} references floating-point helpers: {bad}"
    assert "__aeabi_lmul" in names  # the 64-bit products really are there, as integer helpers


def test_float_helper_pattern_catches_float_code(tmp_path: Path) -> None:
    """The check above can fail: a function with one float division compiled for the M0 references
    __aeabi_fdiv, which the pattern flags."""
    src = tmp_path / "f.c"
    src.write_text("float f(float a, float b) { return a / b; }\n")
    obj = tmp_path / "f.o"
    subprocess.run(["arm-none-eabi-gcc", "-mcpu=cortex-m0", "-mthumb", "-O2", "-c", str(src), "-o", str(obj)],
                   check=True, timeout=60)
    r = subprocess.run([cross.NM, str(obj)], capture_output=True, text=True, check=True, timeout=60)
    assert any(FLOAT_HELPER.match(line.split()[-1]) for line in r.stdout.splitlines())


@pytest.mark.parametrize("target", cross.TARGETS)
def test_no_heap_in_any_image(built: dict[str, Path], target: str) -> None:
    for elf in sorted(built[target].glob("*.elf")):
        bad = sorted(n for n in cross.symbol_names(elf) if HEAP.match(n))
        assert not bad, f"{elf.name} references heap functions: {bad}"


def test_m4f_controller_has_no_fpu_instruction(built: dict[str, Path]) -> None:
    """The controller path is integer only: no VFP instruction (not even a register move used as a
    spill slot) in any function of the core, the codec, the application or the board port, so it
    never needs the FPU context."""
    elf = built["cortex-m4f"] / "controller.elf"
    funcs = stack.disassemble(elf)
    obj = built["cortex-m4f"] / "obj"
    core_objs = sorted([*obj.glob("core/*.o"), *obj.glob("proto/*.o"), *obj.glob("app/*.o"), *obj.glob("board/*.o")])
    core_funcs = set()
    for o in core_objs:
        r = subprocess.run([cross.NM, "--defined-only", str(o)], capture_output=True, text=True, check=True, timeout=60)
        core_funcs |= {line.split()[-1] for line in r.stdout.splitlines() if line.split()[1] in "tT"}
    assert {"cpg_tick", "ctrl_tick", "proto_decode", "cm_can_tx"} <= core_funcs
    for name in sorted(core_funcs & set(funcs)):
        vfp = [f"{hex(a)} {mn} {ops}" for a, mn, ops in funcs[name].insns if mn.startswith("v")]
        assert not vfp, f"{name} uses the FPU: {vfp[:3]}"


@pytest.mark.parametrize("target", cross.TARGETS)
def test_per_function_stack_limit_is_enforced(built: dict[str, Path], target: str, tmp_path: Path) -> None:
    cfg = config(target)
    limit = int(cfg["CM_STACK_LIMIT"])
    assert f"-Wstack-usage={limit}" in cfg["CM_CFLAGS"] and "-fstack-usage" in cfg["CM_CFLAGS"]
    # every linked function's frame is static and within the limit
    for image in CONTROLLER_IMAGES:
        for su in stack.linked_su_files(built[target] / image.replace(".elf", ".map")):
            for line in su.read_text().splitlines():
                where, size, qual = line.split("\t")
                assert qual == "static", f"{where}: {qual} frame"
                assert int(size) <= limit, f"{where}: {size} bytes > {limit}"
    # and the build really refuses a bigger frame (same flags)
    src = tmp_path / "big.c"
    src.write_text(f"void use(char *p);\nvoid big(void) {{ char a[{limit + 64}]; use(a); }}\n")
    r = subprocess.run([cfg["CM_CC"], *cfg["CM_CFLAGS"].split(), "-c", str(src), "-o", str(tmp_path / "big.o")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode != 0 and "stack usage" in r.stderr


@pytest.mark.parametrize("target", cross.TARGETS)
def test_controller_firmware_stack_fits(built: dict[str, Path], target: str) -> None:
    """The board firmware: main loop + application + CPG, with the SysTick interrupt on top."""
    elf = built[target] / "controller.elf"
    res = stack.analyse(elf, handlers=("SysTick_Handler",))
    reserved = cross.symbol_addresses(elf)["__stack_size"]
    assert res.handler_bytes >= stack.EXCEPTION_FRAME_BYTES
    assert res.depth <= reserved, f"worst case {res.depth} bytes > reserved stack {reserved}"
    assert "cpg_tick" in [name for name, _ in res.path]


def test_indirect_calls_reach_the_port_functions(built: dict[str, Path]) -> None:
    """The application calls the port through function pointers; the analysis must follow them
    to the Cortex-M port's functions (and only to functions whose address is taken)."""
    elf = built["cortex-m0"] / "controller.elf"
    funcs = stack.disassemble(elf)
    taken = stack.address_taken(elf, funcs, stack._vector_table_end(elf))
    assert {"can_tx", "now_us"} <= taken
    assert "cpg_tick" not in taken and "Reset_Handler" not in taken


@pytest.mark.parametrize("image", [*GOLDEN_IMAGES, "app_6j.elf"])
@pytest.mark.parametrize("target", cross.TARGETS)
def test_stack_bound_fits_and_covers_the_measured_use(built: dict[str, Path], target: str, image: str,
                                                      tmp_path: Path) -> None:
    elf = built[target] / image
    res = stack.analyse(elf)
    reserved = cross.symbol_addresses(elf)["__stack_size"]
    assert res.depth <= reserved, f"worst case {res.depth} bytes > reserved stack {reserved}"
    assert [name for name, _ in res.path[:3]] == ["Reset_Handler", "main", "golden_run"]
    r = cross.run_qemu(target, elf, tmp_path)
    assert r.returncode == 0, r.stdout
    log = cross.log_values(r.stdout)
    measured = int(log["stack_high_water_bytes"])
    assert int(log["stack_reserved_bytes"]) == reserved
    assert 0 < measured <= res.depth, f"measured {measured} bytes, static bound {res.depth}"
