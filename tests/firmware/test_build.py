"""Build properties of the controller core: strict C99 with gcc and clang, no heap, no mutable
globals, no floating point (-mgeneral-regs-only), the static pool's size is a compile-time
choice, and a run under AddressSanitizer + UndefinedBehaviorSanitizer."""
from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest

from sim.base.core import CORE, ROOT, STRICT, core_sources

HERE = Path(__file__).resolve().parent
OUT = ROOT / "build" / "tests" / "firmware"
LIB = ROOT / "build" / "firmware" / "host" / "libcpgcore.a"


def sh(cmd: list[str], timeout: float = 300, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, **kw)


@pytest.fixture(scope="module")
def host_lib() -> Path:
    r = sh(["make", "-C", str(ROOT / "firmware"), "TARGET=host"])
    assert r.returncode == 0, r.stdout + r.stderr
    assert LIB.exists()
    return LIB


def nm_symbols(lib: Path) -> list[tuple[str, str]]:
    r = sh(["nm", "--defined-only", "-g", str(lib)])
    und = sh(["nm", "-u", str(lib)])
    assert r.returncode == 0 and und.returncode == 0
    rows = []
    for out, kind in ((r.stdout, None), (und.stdout, "U")):
        for line in out.splitlines():
            parts = line.split()
            if len(parts) >= 2 and not line.endswith(":"):
                rows.append((kind or parts[-2], parts[-1]))
    return rows


def test_no_heap_and_only_memset_from_libc(host_lib):
    syms = nm_symbols(host_lib)
    defined = {name for kind, name in syms if kind != "U"}
    undefined = {name for kind, name in syms if kind == "U"} - defined  # outside the archive
    assert not undefined & {"malloc", "calloc", "realloc", "free", "aligned_alloc", "posix_memalign"}
    # nothing from libm or stdio either: the only outside calls are the compiler's memset/memcpy
    assert undefined <= {"memset", "memcpy"}, undefined


def test_no_mutable_globals(host_lib):
    r = sh(["nm", str(host_lib)])
    kinds = {line.split()[-2] for line in r.stdout.splitlines() if len(line.split()) >= 2}
    # B/b: bss, D/d: data, C: common. Read-only tables (R/r) are fine.
    assert not kinds & {"B", "b", "D", "d", "C"}, r.stdout


def test_general_regs_only_refuses_floats_and_accepts_the_core(tmp_path):
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("gcc not installed")
    neg = tmp_path / "neg.c"
    neg.write_text("double half(double x) { return x * 0.5; }\n")
    r = sh([gcc, "-std=c99", "-mgeneral-regs-only", "-c", str(neg), "-o", str(tmp_path / "neg.o")])
    assert r.returncode != 0  # the flag really bites
    for src in core_sources():
        r = sh([gcc, *STRICT, "-mgeneral-regs-only", "-I", str(CORE), "-c", str(src), "-o", str(tmp_path / (src.stem + ".o"))])
        assert r.returncode == 0, r.stderr


@pytest.mark.parametrize("cc", ["gcc", "clang"])
def test_strict_flags_with_both_compilers(tmp_path, cc):
    if shutil.which(cc) is None:
        pytest.skip(f"{cc} not installed")
    for src in core_sources():
        r = sh([cc, *STRICT, "-O2", "-I", str(CORE), "-c", str(src), "-o", str(tmp_path / (src.stem + ".o"))])
        assert r.returncode == 0, r.stderr


def test_static_pool_size_is_a_compile_time_choice(tmp_path):
    prog = tmp_path / "pool.c"
    prog.write_text(
        '#include <stdio.h>\n#include "cpg.h"\n'
        "int main(void) { cpg_config_t cfg; cpg_t c;\n"
        "  if (cpg_default_config(&cfg, CPG_LAYOUT_TWO_LAYER, CPG_MAX_JOINTS) != CPG_OK) return 1;\n"
        "  if (cpg_init(&c, &cfg) != CPG_OK) return 2;\n"
        "  if (cpg_default_config(&cfg, CPG_LAYOUT_TWO_LAYER, CPG_MAX_JOINTS + 1) != CPG_E_JOINTS) return 3;\n"
        '  printf("%u %u\\n", (unsigned)CPG_MAX_JOINTS, (unsigned)sizeof(cpg_t)); return 0; }\n')
    sizes = {}
    for n in (1, 6, 22):
        exe = tmp_path / f"pool{n}"
        srcs = [str(s) for s in core_sources()]
        r = sh(["cc", *STRICT, f"-DCPG_MAX_JOINTS={n}", "-I", str(CORE), str(prog), *srcs, "-o", str(exe)])
        assert r.returncode == 0, r.stderr
        run = sh([str(exe)], timeout=30)
        assert run.returncode == 0, run.stdout
        got_n, size = map(int, run.stdout.split())
        assert got_n == n
        sizes[n] = size
    assert sizes[1] < sizes[6] < sizes[22]
    print(f"\nsizeof(cpg_t): {sizes}")


def build_exe(name: str, srcs: list[Path], extra: list[str]) -> Path:
    """Compiles into a temporary file and renames it into build/tests/firmware (concurrent-safe)."""
    OUT.mkdir(parents=True, exist_ok=True)
    exe = OUT / name
    fd, tmp = tempfile.mkstemp(prefix=f".{name}-", dir=OUT)
    os.close(fd)
    r = sh(["cc", "-std=c99", "-Wall", "-Wextra", "-Werror", *extra, "-I", str(CORE), "-I", str(HERE),
            *map(str, srcs), "-lm", "-o", tmp])
    if r.returncode != 0:
        os.unlink(tmp)
        raise AssertionError(r.stderr)
    os.replace(tmp, exe)
    return exe


def test_core_under_address_and_undefined_sanitizers():
    exe = build_exe("san_driver", [*core_sources(), HERE / "san_driver.c"],
                    ["-O1", "-g", "-fno-omit-frame-pointer", "-fsanitize=address,undefined",
                     "-fno-sanitize-recover=all"])
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=0:abort_on_error=0", UBSAN_OPTIONS="print_stacktrace=1")
    r = sh([str(exe)], timeout=300, env=env)
    print(r.stdout)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "runtime error" not in r.stderr and "AddressSanitizer" not in r.stderr
    assert r.stdout.strip().endswith("ALL OK")
    assert "walk with garbage samples" in r.stdout and "overflow 0" not in r.stdout.split("garbage")[1].splitlines()[0]
