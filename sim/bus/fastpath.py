"""The bus's per-frame I/O in C (sim/bus/csrc/busfast.c), a cffi module built like sim's.

Used by sim/bus/buslog.py (the candump -L writer) and sim/bus/udp_loopback.py (a tick's
datagrams in one sendmmsg, received with recvmmsg). Both keep their Python path: when the module
cannot be built (no C compiler) or CPGWALK_BUS_FAST=0, they do what they did before, and the
frames on the wire and the log are the same bytes either way (tests/simbus/test_fastpath.py,
tests/hil/buslog_golden.py).

The module is named after a hash of its cdef, sources and flags: a change rebuilds, a stale
build is never loaded; it is built in a private directory under build/py/ and renamed into place.
`python -m sim.bus.fastpath` builds it and prints its path.
"""
from __future__ import annotations

import importlib.machinery
import importlib.util
import os
import shutil
import sys
import tempfile
from pathlib import Path
from types import ModuleType
from typing import Any, Optional

from sim.base.cbuild import content_tag

HERE = Path(__file__).resolve().parent
CSRC = HERE / "csrc"
BUILD_DIR = HERE.parent.parent / "build" / "py"
SOURCES = [CSRC / "busfast.c"]
# no contraction or fast-math: the wire stamps are the same doubles Python computes
CFLAGS = ["-O2", "-std=c99", "-fno-fast-math", "-ffp-contract=off", "-Wall", "-Wextra"]

CDEF = r"""
#define BF_TXQ 512
#define BF_DGRAM 4096
#define BF_EXT 0x01
#define BF_RTR 0x02
#define BF_ERR 0x04
typedef struct { uint32_t id; uint8_t flags; uint8_t dlc; uint8_t len; uint8_t data[8]; } bf_frame_t;
typedef struct {
    void *fp; char channel[64]; double bitrate; double offset, wire_t, cycle_t;
    long frames, busy_bits, overrun_cycles; int write_error; ...;
} bf_log_t;
int bf_log_open(bf_log_t *l, const char *path);
void bf_log_cycle(bf_log_t *l, double t);
void bf_log_frame(bf_log_t *l, const bf_frame_t *f, int rx);
void bf_log_line(bf_log_t *l, int len, const char *line);
int bf_log_close(bf_log_t *l);
int bf_frame_bits(int n_bytes);
typedef struct {
    int rx_fd, tx_fd; uint32_t own_addr; uint16_t own_port; uint32_t dst_addr; uint16_t dst_port;
    unsigned long own_dropped, wire_errors; unsigned long tx_calls, rx_calls, polls; int err;
    int q_n, q_at; int tx_n, tx_sent; bf_frame_t txq[...]; ...;
} bf_udp_t;
int bf_udp_wait(bf_udp_t *u, double timeout_s);
int bf_udp_next(bf_udp_t *u, bf_frame_t *f, const uint8_t **raw, int *raw_len);
int bf_pack(const bf_frame_t *f, double ts, uint8_t *out);
int bf_unpack(const uint8_t *in, int len, bf_frame_t *f);
int bf_tx_add(bf_udp_t *u, uint32_t id, int flags, int dlc, const uint8_t *data, int len);
int bf_tx_flush(bf_udp_t *u, bf_log_t *log, double ts);
"""


def _digest() -> str:
    """The module's name tag: its C sources, the cdef, the flags, the compiler and the platform."""
    return content_tag((p for p in CSRC.iterdir() if p.suffix in (".c", ".h")), CDEF, tuple(CFLAGS))


def module_name() -> str:
    return f"_busfast_{_digest()}"


def build(verbose: bool = False) -> Path:
    name = module_name()
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        p = BUILD_DIR / f"{name}{suffix}"
        if p.exists():
            return p
    import cffi  # only needed when building

    BUILD_DIR.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{name}-", dir=BUILD_DIR))
    try:
        ffi = cffi.FFI()
        ffi.cdef(CDEF)
        ffi.set_source(name, '#include "busfast.h"\n', sources=[str(p) for p in SOURCES],
                       include_dirs=[str(CSRC)], extra_compile_args=CFLAGS)
        built = Path(ffi.compile(tmpdir=str(tmp), verbose=verbose))
        final = BUILD_DIR / built.name
        os.replace(built, final)
        return final
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


_loaded: Optional[tuple[Any, Any]] = None
_failed: Optional[str] = None


def load() -> Optional[tuple[Any, Any]]:
    """(ffi, lib), or None when the fast path is off (CPGWALK_BUS_FAST=0) or cannot be built
    (why: `unavailable()`); the callers then take their Python path."""
    global _loaded, _failed
    if os.environ.get("CPGWALK_BUS_FAST", "1") == "0":
        return None
    if _loaded is not None or _failed is not None:
        return _loaded
    try:
        path = build()
        spec = importlib.util.spec_from_file_location(module_name(), path)
        assert spec is not None and spec.loader is not None
        mod: ModuleType = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        _loaded = (mod.ffi, mod.lib)  # type: ignore[attr-defined]
    except Exception as exc:  # no compiler, no cffi: the Python path works, only slower
        _failed = f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
    return _loaded


def unavailable() -> Optional[str]:
    load()
    return _failed


if __name__ == "__main__":
    print(build(verbose="-v" in sys.argv))
