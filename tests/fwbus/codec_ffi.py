"""Builds the protocol codec (firmware/proto, the sources listed in its sources.mk) and the host's
UDP wire format (firmware/port/host/udp_wire.c) into a cffi module (API mode, the firmware's strict flags) under build/py/ and loads it;
the declarations come from the real headers through the preprocessor (sim.base.cbuild).

`from tests.fwbus.codec_ffi import load; ffi, lib = load()`. The module's folder carries a hash of the
sources and flags, so an edited source gives a fresh build and a stale one is never loaded.
"""
from __future__ import annotations

import pathlib
import sys
import tempfile
from typing import Any

from sim.base import cbuild

ROOT = cbuild.REPO_ROOT
PROTO = ROOT / "firmware" / "proto"
HOSTP = ROOT / "firmware" / "port" / "host"
# the firmware's flags (firmware/Makefile STRICT), applied to the firmware sources (compiled on their
# own first); cffi's generated glue is not C99-pedantic clean, so it is compiled with the defaults
CFLAGS = [*cbuild.strict_flags(), "-O1", "-fPIC"]
HEADERS = ["proto.h", "udp_wire.h"]


def sources() -> list[pathlib.Path]:
    """The codec's C sources, read from firmware/proto/sources.mk (the single list)."""
    return [PROTO / s for s in cbuild.make_list(PROTO / "sources.mk", "PROTO_SRCS")] + [HOSTP / "udp_wire.c"]


def _cdef(tmp: pathlib.Path) -> str:
    """The declarations of proto.h and udp_wire.h through the preprocessor (never copied by hand)."""
    return cbuild.preprocessed_cdef(HEADERS, [PROTO, HOSTP], tmp, const_prefixes=("PROTO_", "UDPW_"))


def load() -> tuple[Any, Any]:
    """(ffi, lib) of the codec, building it first when the sources changed."""
    files = [*sources(), *PROTO.glob("*.h"), HOSTP / "udp_wire.h", PROTO / "sources.mk", pathlib.Path(__file__)]
    tag = "codec-" + cbuild.content_tag(files, CFLAGS)
    name = "_proto_codec_" + tag.replace("-", "_")

    def make(tmp: pathlib.Path) -> str:
        import cffi
        objs = cbuild.compile_objects(sources(), tmp, CFLAGS, [PROTO, HOSTP])
        ffi = cffi.FFI()
        ffi.cdef(_cdef(tmp))
        ffi.set_source(name, '#include "proto.h"\n#include "udp_wire.h"',
                       include_dirs=[str(PROTO), str(HOSTP)], extra_objects=objs)
        return ffi.compile(tmpdir=str(tmp), verbose=False)

    return cbuild.load_module(cbuild.install(tag, name, make))


def cdef_text() -> str:
    """The cdef as load() gives it to cffi (for a reader, or a test)."""
    with tempfile.TemporaryDirectory() as tmp:
        return _cdef(pathlib.Path(tmp))


if __name__ == "__main__":
    ffi, lib = load()
    print(f"codec module loaded: {ffi}, {lib}", file=sys.stderr)
