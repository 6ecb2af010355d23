"""Builds the protocol codec (firmware/proto, the sources listed in its sources.mk) and the host's
UDP wire format (firmware/port/host/udp_wire.c) into a cffi module (API mode, the firmware's strict flags) under build/py/ and loads it.

`from tests.bus.codec_ffi import load; ffi, lib = load()`. The module name carries a hash of the
sources and flags, so an edited source gives a fresh build and a stale one is never loaded.
"""
from __future__ import annotations

import hashlib
import importlib.util
import os
import pathlib
import re
import subprocess
import sys
import tempfile
from types import ModuleType
from typing import Any

ROOT = pathlib.Path(__file__).resolve().parents[2]
PROTO = ROOT / "firmware" / "proto"
HOSTP = ROOT / "firmware" / "port" / "host"
BUILD = ROOT / "build" / "py"
# the firmware's flags, applied to the firmware sources (compiled on their own first); cffi's
# generated glue is not C99-pedantic clean, so it is compiled with the default flags and linked
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Wconversion", "-Werror", "-O1", "-fPIC"]

CDEF = """
typedef struct { uint32_t id; uint8_t len; uint8_t flags; uint8_t data[8]; } proto_frame_t;
typedef struct { uint8_t command, node; } proto_nmt_t;
typedef struct { uint8_t counter; } proto_sync_t;
typedef struct { uint16_t error_code; uint8_t error_register, info, counter; } proto_emcy_t;
typedef struct { uint8_t state; } proto_heartbeat_t;
typedef struct { int16_t position; int16_t velocity; int16_t effort; uint8_t status; uint8_t counter; } proto_servo_state_t;
typedef struct { int16_t target; uint8_t control; uint8_t counter; } proto_servo_cmd_t;
typedef struct { int16_t x, y, z; uint8_t counter; } proto_vec3_t;
typedef struct { int16_t force_z; int16_t cop_x, cop_y; uint8_t contact; uint8_t counter; } proto_foot_t;
typedef struct { uint8_t mode, stage, teacher_needed, hold; uint16_t omega; uint16_t k; uint16_t error; uint8_t counter; } proto_ctrl_status_t;
typedef struct { uint16_t rx_malformed, rx_lost, rx_duplicate; uint8_t overflow; uint8_t counter; } proto_ctrl_diag_t;
typedef struct { uint8_t refused_state, refused_unlearned, refused_stale, refused_arg, refused_queue, failed;
                 uint8_t last_command; uint8_t last_result; uint8_t learned; uint8_t stopping; uint8_t counter; } proto_ctrl_diag_cmd_t;
typedef struct { uint8_t command, arg, counter; } proto_ctrl_cmd_t;
typedef struct { uint8_t bank; uint8_t counter; int16_t q[3]; } proto_ctrl_teach_t;
typedef struct { uint8_t command; uint16_t index; uint8_t subindex; uint32_t data; } proto_sdo_t;
typedef struct {
    uint8_t kind; uint8_t node;
    union {
        proto_nmt_t nmt; proto_sync_t sync; proto_emcy_t emcy; proto_heartbeat_t hb;
        proto_servo_state_t servo_state; proto_servo_cmd_t servo_cmd; proto_vec3_t vec3;
        proto_foot_t foot; proto_ctrl_status_t status; proto_ctrl_diag_t diag;
        proto_ctrl_diag_cmd_t diag_cmd; proto_ctrl_cmd_t cmd; proto_ctrl_teach_t teach;
        proto_sdo_t sdo;
    } u;
} proto_msg_t;
enum {
    PROTO_MSG_NONE, PROTO_MSG_NMT, PROTO_MSG_SYNC, PROTO_MSG_EMCY, PROTO_MSG_HEARTBEAT,
    PROTO_MSG_SERVO_STATE, PROTO_MSG_SERVO_CMD, PROTO_MSG_IMU_GYRO, PROTO_MSG_IMU_ACCEL,
    PROTO_MSG_FOOT, PROTO_MSG_CTRL_STATUS, PROTO_MSG_CTRL_DIAG, PROTO_MSG_CTRL_CMD,
    PROTO_MSG_CTRL_TEACH, PROTO_MSG_CTRL_DIAG_CMD, PROTO_MSG_SDO_REQ, PROTO_MSG_SDO_RESP,
    PROTO_MSG_COUNT
};
#define PROTO_OK ...
#define PROTO_E_NULL ...
#define PROTO_E_ID ...
#define PROTO_E_LEN ...
#define PROTO_E_RANGE ...
#define PROTO_E_KIND ...
#define PROTO_E_NODE ...
int proto_decode(const proto_frame_t *f, proto_msg_t *m);
int proto_encode(const proto_msg_t *m, proto_frame_t *f);
uint8_t proto_sync_next(uint8_t counter);
unsigned proto_sync_delta(uint8_t from, uint8_t to);
const char *proto_joint_name(unsigned joint);
int proto_joint_index(const char *name);
int16_t proto_joint_lo(unsigned joint);
int16_t proto_joint_hi(unsigned joint);
int proto_node_known(unsigned node);
#define UDPW_OK ...
#define UDPW_E_FORMAT ...
#define UDPW_E_TRUNC ...
#define UDPW_E_SPACE ...
#define UDPW_E_FIELD ...
int udpw_encode(const proto_frame_t *f, uint64_t timestamp_bits, uint8_t *out, size_t cap);
int udpw_decode(const uint8_t *in, size_t len, proto_frame_t *f);
"""


def sources() -> list[pathlib.Path]:
    """The codec's C sources, read from firmware/proto/sources.mk (the single list)."""
    text = (PROTO / "sources.mk").read_text()
    m = re.search(r"^PROTO_SRCS\s*:?=\s*(.+)$", text, re.M)
    if not m:
        raise RuntimeError(f"{PROTO / 'sources.mk'}: no PROTO_SRCS line")
    return [PROTO / s for s in m.group(1).split()] + [HOSTP / "udp_wire.c"]


def _digest() -> str:
    h = hashlib.sha256()
    for p in sorted(sources()) + sorted(PROTO.glob("*.h")) + [HOSTP / "udp_wire.h"]:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    h.update(CDEF.encode())
    h.update(" ".join(CFLAGS).encode())
    return h.hexdigest()[:12]


def _import(name: str, path: pathlib.Path) -> ModuleType:
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def load() -> tuple[Any, Any]:
    """(ffi, lib) of the codec, building it first when the sources changed."""
    name = f"_proto_codec_{_digest()}"
    BUILD.mkdir(parents=True, exist_ok=True)
    found = sorted(BUILD.glob(f"{name}.*.so")) + sorted(BUILD.glob(f"{name}.so"))
    if not found:
        import cffi

        # build in a private temp dir, then move the module in: a concurrent or interrupted build
        # never leaves a half-written module under the final name
        with tempfile.TemporaryDirectory(dir=BUILD) as tmp:
            objs = []
            for src in sources():
                obj = pathlib.Path(tmp) / (src.stem + ".o")
                subprocess.run(["cc", *CFLAGS, "-I", str(PROTO), "-I", str(HOSTP), "-c", str(src), "-o", str(obj)],
                               check=True)
                objs.append(str(obj))
            ffi = cffi.FFI()
            ffi.cdef(CDEF)
            ffi.set_source(name, '#include "proto.h"\n#include "udp_wire.h"',
                           include_dirs=[str(PROTO), str(HOSTP)], extra_objects=objs)
            built = pathlib.Path(ffi.compile(tmpdir=tmp, verbose=False))
            final = BUILD / built.name
            os.replace(built, final)
        found = [final]
    mod = _import(name, found[0])
    return mod.ffi, mod.lib


if __name__ == "__main__":
    ffi, lib = load()
    print(f"codec module loaded: {ffi}, {lib}", file=sys.stderr)
