"""Builds the double-precision C++/Eigen reference model (cpg_ref.cpp) together with the
fixed-point core into one cffi module, so a test can drive both from one ffi:

    from tests.reference.ref_model import load_ref
    ffi, lib = load_ref()        # lib.cpg_* (fixed point) and lib.cpgref_* (double)

The core is compiled exactly as in sim.base.core (strict C99 flags, sim.base.cbuild); the reference with
g++ -std=c++17 -O2 against Eigen 3 (Debian: libeigen3-dev).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from sim.base import core as fw

HERE = Path(__file__).resolve().parent
EIGEN = Path("/usr/include/eigen3")
def build_ref(quiet: bool = True) -> Path:
    import cffi

    if not (EIGEN / "Eigen" / "Dense").exists():
        raise fw.BuildError(f"{EIGEN}: Eigen 3 headers missing (apt-get install libeigen3-dev)")
    extra = (HERE / "cpg_ref.cpp", HERE / "cpg_ref.h", Path(__file__))
    tag = "ref-" + fw.digest({}, extra)
    name = "_cpgref_" + tag.replace("-", "_")

    def make(tmp: Path) -> str:
        objs = fw.compile_core(tmp, [])
        ffi = cffi.FFI()
        # the core's headers and cpg_ref.h through the preprocessor: no declaration copied by hand
        ffi.cdef(fw.core_cdef(tmp, [], ("cpg_ref.h",), (HERE,)) + fw.HARNESS_CDEF)
        ffi.set_source(name, '#include "cpg_ref.h"\n' + fw.HARNESS, source_extension=".cpp",
                       sources=[str(HERE / "cpg_ref.cpp")],
                       include_dirs=[str(fw.CORE), str(HERE), str(EIGEN)], extra_objects=objs,
                       extra_compile_args=["-std=c++17", "-O2"])
        return ffi.compile(tmpdir=str(tmp), verbose=not quiet)

    return fw.install(tag, name, make)


def load_ref() -> tuple[Any, Any]:
    return fw.load_module(build_ref())


class RefModel:
    """The double model as a Python object (destroyed with it)."""

    def __init__(self, ffi: Any, lib: Any, cfg: Any) -> None:
        self.ffi, self.lib = ffi, lib
        self.n = int(cfg.n_joints)
        self.ptr = ffi.gc(lib.cpgref_create(cfg), lib.cpgref_destroy)

    def learn(self) -> None:
        self.lib.cpgref_learn(self.ptr)

    def free_run(self) -> int:
        return int(self.lib.cpgref_free_run(self.ptr))

    def import_params(self, params: Any) -> int:
        return int(self.lib.cpgref_import(self.ptr, params))

    def run(self, teach: np.ndarray | None, n_ticks: int | None = None,
            teacher_off_when_free: bool = True) -> tuple[np.ndarray, np.ndarray]:
        ffi = self.ffi
        if teach is not None:
            t = np.ascontiguousarray(np.asarray(teach, dtype=np.float64).reshape(-1, self.n))
            n_ticks = t.shape[0]
            tp = ffi.cast("const double *", ffi.from_buffer(t))
        else:
            assert n_ticks is not None
            tp = ffi.NULL
        out = np.zeros((n_ticks, self.n))
        mode = np.zeros(n_ticks, dtype=np.uint8)
        self.lib.cpgref_run(self.ptr, tp, n_ticks, 1 if teacher_off_when_free else 0,
                            ffi.cast("double *", ffi.from_buffer(out)), ffi.cast("uint8_t *", ffi.from_buffer(mode)))
        return out, mode

    def status(self) -> Any:
        s = self.ffi.new("cpgref_status_t *")
        self.lib.cpgref_status(self.ptr, s)
        return s
