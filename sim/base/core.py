"""Builds the fixed-point controller core (firmware/core) into a cffi module and loads it.

    from sim.base.core import load
    ffi, lib = load()

The core binding lives in the base layer because teachers (offline learning, teachers.learn), hil
(the controller's shadow, hil/shadow.py) and the tests all run the very core the firmware runs.

API mode: the core's own headers are the interface (preprocessed into the cdef), the core's
sources (the list in firmware/core/sources.mk) are compiled with the firmware's strict flags
(firmware/Makefile STRICT: -std=c99 -Wall -Wextra -Wpedantic -Wconversion -Werror) into objects that
are linked into the module; only cffi's generated wrapper is compiled with the compiler's defaults.
The plumbing (flags, preprocessing, staged install) is sim.base.cbuild's.

The module goes to build/py/<hash>/, where <hash> covers every core source, this file and the
flags, so a changed source means a new build and stale builds are never loaded. Two processes
building at once each build in a private temporary directory and rename it into place; the loser
discards its copy.

Besides the core API the module has one harness function for fast offline runs,
`cpgpy_run` (see HARNESS below; `run()` wraps it), which runs thousands of ticks in one call
(the tests use it; anyone may).
"""
from __future__ import annotations

import argparse
import hashlib
import sys
import sysconfig
from pathlib import Path
from typing import Any

import numpy as np

from sim.base import cbuild
from sim.base.cbuild import BUILD, CC, BuildError, install, load_module
from sim.base.paths import REPO_ROOT

ROOT = REPO_ROOT
CORE = ROOT / "firmware" / "core"
STRICT = [*cbuild.strict_flags(), "-O2", "-fPIC"]
HEADERS = ["fix.h", "cpg_osc.h", "cpg_pattern.h", "cpg.h", "hdg.h"]
Q27 = float(1 << 27)

# Batch driver compiled into the module (not part of the firmware): runs n ticks of a
# controller over a teacher array. valid[k] == 0 means "no teacher sample at tick k"; with
# teacher_off_when_free the teacher is withheld from the first tick the controller is FREE.
HARNESS = r"""
#include "cpg.h"
#include "hdg.h"
static int cpgpy_run(cpg_t *c, const int32_t *teach, const uint8_t *valid, uint32_t n_ticks,
                     int teacher_off_when_free, int32_t *out, uint8_t *mode)
{
    uint32_t k;
    const unsigned n = c->cfg.n_joints;
    for (k = 0; k < n_ticks; k++) {
        const int32_t *t = teach ? teach + (size_t)k * n : NULL;
        int rc;
        if (valid && !valid[k]) t = NULL;
        if (teacher_off_when_free && c->mode == CPG_MODE_FREE) t = NULL;
        rc = cpg_tick(c, t, out + (size_t)k * n);
        if (rc < 0) return rc;
        if (mode) mode[k] = (uint8_t)rc;
    }
    return 0;
}
"""
HARNESS_CDEF = """
int cpgpy_run(cpg_t *c, const int32_t *teach, const uint8_t *valid, uint32_t n_ticks,
              int teacher_off_when_free, int32_t *out, uint8_t *mode);
"""


__all__ = ["BUILD", "CC", "BuildError", "install", "load_module", "core_sources", "digest", "build", "load",
           "compile_core", "core_cdef", "enum_names", "to_q27", "from_q27", "default_config", "run"]


def core_sources() -> list[Path]:
    """The core's .c files, from CORE_SRCS in firmware/core/sources.mk (the single list)."""
    return [CORE / name for name in cbuild.make_list(CORE / "sources.mk", "CORE_SRCS")]


def digest(defines: dict[str, int], extra_files: tuple[Path, ...] = ()) -> str:
    """Content hash of the core sources, this file, extra_files, the flags and the platform."""
    h = hashlib.sha256()
    files = set(core_sources()) | set(CORE.glob("*.h")) | {CORE / "sources.mk", Path(__file__)}
    for p in sorted(files | set(extra_files)):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    h.update(repr((CC, STRICT, sorted(defines.items()), sys.version_info[:2], sysconfig.get_platform())).encode())
    return h.hexdigest()[:16]


def _cdef(tmp: Path, dflags: list[str], extra_headers: tuple[str, ...] = (),
          extra_dirs: tuple[Path, ...] = ()) -> str:
    """The headers (and extra_headers that build on them), preprocessed (sim.base.cbuild) with the
    compile-time checks dropped, plus every integer #define as an API-mode constant, plus the harness."""
    return cbuild.preprocessed_cdef([*HEADERS, *extra_headers], [CORE, *extra_dirs], tmp,
                                    const_prefixes=("CPG_", "FIX_", "HDG_"),
                                    cpp_flags=["-DFIX_PROTOTYPES_ONLY", "-DFIX_INLINE=", *dflags],
                                    drop=("fix_arith_shift_check",)) + HARNESS_CDEF


def compile_core(tmp: Path, dflags: list[str]) -> list[str]:
    """Compiles every core source with the strict flags into tmp; returns the object paths."""
    return cbuild.compile_objects(core_sources(), tmp, [*STRICT, *dflags], [CORE])


def core_cdef(tmp: Path, dflags: list[str], extra_headers: tuple[str, ...] = (),
              extra_dirs: tuple[Path, ...] = ()) -> str:
    """The cffi cdef of the core API (see _cdef), without the harness."""
    return _cdef(tmp, dflags, extra_headers, extra_dirs).replace(HARNESS_CDEF, "")


def build(defines: dict[str, int] | None = None, quiet: bool = True) -> Path:
    """Builds (if needed) and returns the directory holding the module for these -D defines."""
    import cffi  # only needed to build

    defines = dict(defines or {})
    dflags = [f"-D{k}={v}" for k, v in sorted(defines.items())]
    tag = digest(defines)
    name = f"_cpgcore_{tag}"

    def make(tmp: Path) -> str:
        objs = compile_core(tmp, dflags)
        ffi = cffi.FFI()
        ffi.cdef(_cdef(tmp, dflags))
        ffi.set_source(name, HARNESS, include_dirs=[str(CORE)], extra_objects=objs,
                       extra_compile_args=["-O2", *dflags])
        return ffi.compile(tmpdir=str(tmp), verbose=not quiet)

    return install(tag, name, make)


def load(defines: dict[str, int] | None = None) -> tuple[Any, Any]:
    """(ffi, lib) of the core, built on first use and whenever a core source changed."""
    return load_module(build(defines))


def enum_names(lib: Any, prefix: str) -> dict[int, str]:
    """{value: name} of the core's enum constants with a prefix, e.g. enum_names(lib, "CPG_STAGE_")
    -> {0: "none", 1: "adapt", ...}; read from the header through cffi, so never out of date."""
    return {int(getattr(lib, n)): n[len(prefix):].lower() for n in dir(lib) if n.startswith(prefix)}


def to_q27(x: Any) -> np.ndarray:
    """rad (float array) -> Q4.27 int32, rounded to nearest, saturated to the int32 range."""
    a = np.rint(np.asarray(x, dtype=np.float64) * Q27)
    return np.clip(a, -(2**31), 2**31 - 1).astype(np.int32)


def from_q27(x: Any) -> np.ndarray:
    """Q4.27 int32 -> float64."""
    return np.asarray(x, dtype=np.float64) / Q27


def default_config(ffi: Any, lib: Any, n_joints: int, layout: str = "two_layer") -> Any:
    """A cpg_config_t* filled with the core's defaults for a layout ("two_layer" | "per_joint")."""
    cfg = ffi.new("cpg_config_t *")
    lay = lib.CPG_LAYOUT_TWO_LAYER if layout == "two_layer" else lib.CPG_LAYOUT_PER_JOINT
    rc = lib.cpg_default_config(cfg, lay, n_joints)
    if rc != 0:
        raise ValueError(f"cpg_default_config: error {rc} for {n_joints} joints, layout {layout}")
    return cfg


def run(ffi: Any, lib: Any, cpg: Any, teach_rad: np.ndarray | None, n_ticks: int | None = None,
        valid: np.ndarray | None = None, teacher_off_when_free: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Runs n ticks (teach_rad: shape (n_ticks, n_joints) in rad, or None for no teacher).
    Returns (outputs in rad, shape (n_ticks, n_joints); mode per tick)."""
    n = int(cpg.cfg.n_joints)
    if teach_rad is not None:
        teach = np.ascontiguousarray(to_q27(teach_rad).reshape(-1, n))
        n_ticks = teach.shape[0]
        tp = ffi.cast("const int32_t *", ffi.from_buffer(teach))
    else:
        if n_ticks is None:
            raise ValueError("run: n_ticks is needed without a teacher")
        tp = ffi.NULL
    out = np.zeros((n_ticks, n), dtype=np.int32)
    mode = np.zeros(n_ticks, dtype=np.uint8)
    vp = ffi.NULL
    if valid is not None:
        v = np.ascontiguousarray(np.asarray(valid, dtype=np.uint8))
        vp = ffi.cast("const uint8_t *", ffi.from_buffer(v))
    rc = lib.cpgpy_run(cpg, tp, vp, n_ticks, 1 if teacher_off_when_free else 0,
                       ffi.cast("int32_t *", ffi.from_buffer(out)), ffi.cast("uint8_t *", ffi.from_buffer(mode)))
    if rc != 0:
        raise RuntimeError(f"cpg_tick failed with {rc}")
    return from_q27(out), mode


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim.base.core", description=__doc__.splitlines()[0])
    ap.add_argument("--verbose", action="store_true", help="show the compiler commands")
    args = ap.parse_args(argv)
    try:
        d = build(quiet=not args.verbose)
    except BuildError as e:
        print(f"sim.base.core: {e}", file=sys.stderr)
        return 1
    print(d)
    return 0


if __name__ == "__main__":
    sys.exit(main())
