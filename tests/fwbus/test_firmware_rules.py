"""The codec and the controller application follow the firmware rules: C99 with the strict flags,
no floating point (they build with -mgeneral-regs-only, under which GCC refuses any float use on
x86-64), no heap (no malloc/calloc/realloc/free referenced), and they cross-compile for Cortex-M."""
from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest

from sim.base.cbuild import strict_flags
from tests.fwbus.build_util import FW, source_list

STRICT = strict_flags()   # firmware/strict.mk, the one definition
INCLUDES = [f"-I{FW / d}" for d in ("core", "proto", "port", "app", "port/host")]
# the controller path: codec, application, and the UDP wire codec (the host's sockets are not)
SOURCES = source_list("proto", "PROTO_SRCS") + source_list("app", "APP_SRCS") + [FW / "port/host/udp_wire.c"]
HEAP = {"malloc", "calloc", "realloc", "free", "aligned_alloc", "posix_memalign"}


def compile_all(cc: str, flags: list[str], srcs: list[Path], out: Path) -> list[Path]:
    objs = []
    for s in srcs:
        o = out / (s.stem + ".o")
        r = subprocess.run([cc, *STRICT, *flags, *INCLUDES, "-c", str(s), "-o", str(o)],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, f"{cc} {s.name}:\n{r.stderr}"
        objs.append(o)
    return objs


def undefined_symbols(nm: str, objs: list[Path]) -> set[str]:
    r = subprocess.run([nm, "-u", *map(str, objs)], capture_output=True, text=True, timeout=60, check=True)
    return {ln.split()[-1] for ln in r.stdout.splitlines() if ln.strip() and not ln.endswith(":")}


def test_no_float_no_heap_host() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        objs = compile_all("gcc", ["-O2", "-mgeneral-regs-only"], SOURCES, Path(tmp))
        used = undefined_symbols("nm", objs)
    assert not used & HEAP, used & HEAP


@pytest.mark.parametrize("cpu", ["cortex-m4", "cortex-m0"])
def test_cross_compiles_for_cortex_m(cpu: str) -> None:
    cc = shutil.which("arm-none-eabi-gcc")
    if cc is None:
        pytest.skip("arm-none-eabi-gcc missing (bash .ci/bootstrap.sh installs it)")
    srcs = source_list("proto", "PROTO_SRCS") + source_list("app", "APP_SRCS")
    with tempfile.TemporaryDirectory() as tmp:
        objs = compile_all(cc, [f"-mcpu={cpu}", "-mthumb", "-Os", "-mfloat-abi=soft"], srcs, Path(tmp))
        used = undefined_symbols(shutil.which("arm-none-eabi-nm") or "arm-none-eabi-nm", objs)
    assert not used & HEAP
    assert not {s for s in used if s.startswith(("__aeabi_f", "__aeabi_d", "__addsf", "__adddf"))}, used
