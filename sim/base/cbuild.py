"""Building firmware C into cffi modules: the one implementation of the plumbing.

Used by sim.base.core (the fixed-point core), tests/fwbus/codec_ffi.py (the protocol codec and
the host's UDP wire format) and tests/reference/ref_model.py (the Eigen reference beside the core).

- `strict_flags()`: the firmware's strict flags, read from `STRICT :=` in firmware/Makefile (the one
  definition; the firmware sources are compiled with them on their own, cffi's generated glue with
  the compiler's defaults because it is not C99-pedantic clean).
- `make_list()`: a source list from a sources.mk (the same list Make builds).
- `preprocessed_cdef()`: the cdef from the real headers through the preprocessor (an empty
  <stdint.h>/<stddef.h>: cffi knows those types), plus their integer #defines as API-mode
  constants, so no declaration is copied by hand.
- `install()` / `load_module()`: builds land in build/py/<tag>/ (tag = a content hash of everything
  that goes in), staged in a private temporary directory and renamed into place, so concurrent
  builders never see a partial module and a stale build is never loaded.
"""
from __future__ import annotations

import hashlib
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

from sim.base.paths import REPO_ROOT

FIRMWARE = REPO_ROOT / "firmware"
# CPGWALK_PY_BUILD overrides where modules are built (tests use a private directory)
BUILD = Path(os.environ.get("CPGWALK_PY_BUILD", str(REPO_ROOT / "build" / "py")))
CC = os.environ.get("CC", "cc")


class BuildError(RuntimeError):
    """A build step failed (the message carries the compiler's output)."""


def make_list(mk: Path, var: str) -> list[str]:
    """The words of `VAR := ...` (or `=`) in a makefile fragment; BuildError if it has none."""
    m = re.search(rf"^{re.escape(var)}\s*:?=\s*(.*)$", mk.read_text(), re.M)
    if not m:
        raise BuildError(f"{mk}: no {var} line")
    return m.group(1).split()


def strict_flags() -> list[str]:
    """The firmware's warning/standard flags (STRICT in firmware/strict.mk, their one definition,
    included by firmware/Makefile and cortex-m.mk), without optimisation."""
    return make_list(FIRMWARE / "strict.mk", "STRICT")


def run(cmd: Sequence[str], cwd: Path | None = None) -> str:
    r = subprocess.run(list(cmd), cwd=cwd, capture_output=True, text=True, timeout=300)
    if r.returncode != 0:
        raise BuildError(f"{' '.join(cmd)} failed:\n{r.stdout}{r.stderr}")
    return r.stdout


def compile_objects(sources: Iterable[Path], out_dir: Path, flags: Sequence[str],
                    include_dirs: Sequence[Path]) -> list[str]:
    """Compiles each source on its own with `flags` into out_dir; returns the object paths."""
    inc = [f"-I{d}" for d in include_dirs]
    objs = []
    for src in sources:
        obj = out_dir / (src.stem + ".o")
        run([CC, *flags, *inc, "-c", str(src), "-o", str(obj)])
        objs.append(str(obj))
    return objs


def preprocessed_cdef(headers: Sequence[str], include_dirs: Sequence[Path], tmp: Path, *,
                      const_prefixes: Sequence[str], cpp_flags: Sequence[str] = (),
                      drop: Sequence[str] = ()) -> str:
    """The headers as the compiler sees them (declarations only), for cffi's cdef.

    Lines containing a string of `drop` are removed (compile-time checks cffi cannot parse). Every
    object-like integer #define whose name starts with one of `const_prefixes`, in the headers
    themselves, becomes `#define NAME ...` (cffi takes its value from the compiled module)."""
    fake = tmp / "fakeinc"
    fake.mkdir(exist_ok=True)
    for std in ("stdint.h", "stddef.h"):
        (fake / std).write_text("")
    src = tmp / "cdef_all.h"
    src.write_text("".join(f'#include "{n}"\n' for n in headers))
    inc = [a for d in include_dirs for a in ("-I", str(d))]
    text = run([CC, "-E", "-P", "-nostdinc", "-I", str(fake), *inc, *cpp_flags, str(src)])
    text = "\n".join(line for line in text.splitlines() if not any(d in line for d in drop))
    pat = re.compile(rf"^#define[ \t]+((?:{'|'.join(map(re.escape, const_prefixes))})[A-Z0-9_]*)[ \t]+(\S.*)$", re.M)
    consts = []
    for n in headers:
        path = next((d / n for d in include_dirs if (d / n).exists()), None)
        if path is None:
            raise BuildError(f"{n}: not found in {', '.join(map(str, include_dirs))}")
        for m in pat.finditer(path.read_text()):
            if "(" in m.group(1) or re.search(r"\b(static|inline)\b|[\"{]", m.group(2)):
                continue  # function-like, an initializer or not an integer constant
            consts.append(f"#define {m.group(1)} ...")
    return text + "\n" + "\n".join(dict.fromkeys(consts)) + "\n"


def content_tag(files: Iterable[Path], *extra: Any) -> str:
    """A hash of the files (name and bytes), `extra` (flags, defines), the compiler and the platform."""
    h = hashlib.sha256()
    for p in sorted(set(files)):
        h.update(p.name.encode())
        h.update(p.read_bytes())
    h.update(repr((CC, extra, sys.version_info[:2], sysconfig.get_platform())).encode())
    return h.hexdigest()[:16]


def install(tag: str, name: str, make: Callable[[Path], Any], build_dir: Path | None = None) -> Path:
    """Builds once into <build>/<tag>/: make(tmpdir) returns the built extension file; the result is
    staged and renamed into place atomically (a concurrent builder's copy wins or loses whole)."""
    build_dir = build_dir or BUILD
    final = build_dir / tag
    if (final / ".complete").exists():
        return final
    build_dir.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{tag}-", dir=build_dir))
    try:
        out = Path(make(tmp))
        stage = Path(tempfile.mkdtemp(prefix=f".{tag}-stage-", dir=build_dir))
        shutil.copy2(out, stage / out.name)
        (stage / ".complete").write_text(name + "\n")
        try:
            os.rename(stage, final)  # atomic; fails if another process got there first
        except OSError:
            shutil.rmtree(stage, ignore_errors=True)
            if not (final / ".complete").exists():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return final


_loaded: dict[str, tuple[Any, Any]] = {}


def load_module(d: Path) -> tuple[Any, Any]:
    """(ffi, lib) of the module installed in directory d (cached per directory)."""
    key = str(d)
    if key not in _loaded:
        name = (d / ".complete").read_text().strip()
        path = next(d.glob(f"{name}*.so"))
        spec = importlib.util.spec_from_file_location(name, path)
        assert spec and spec.loader
        mod: ModuleType = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        _loaded[key] = (mod.ffi, mod.lib)  # type: ignore[attr-defined]
    return _loaded[key]
