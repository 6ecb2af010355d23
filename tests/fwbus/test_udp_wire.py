"""The C encoder/decoder of python-can's udp_multicast wire format (firmware/port/host/udp_wire.c)
against python-can 4.6.1's own pack_message/unpack_message."""
from __future__ import annotations

import struct
from typing import Any

import can
import msgpack
import pytest
from can.interfaces.udp_multicast.utils import pack_message, unpack_message
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.fwbus import dbc_map
from tests.fwbus.codec_ffi import load


@pytest.fixture(scope="module")
def c() -> tuple[Any, Any]:
    return load()


def c_decode(ffi: Any, lib: Any, data: bytes) -> tuple[int, Any]:
    f = ffi.new("proto_frame_t *")
    buf = ffi.new("uint8_t[]", data) if data else ffi.new("uint8_t[1]")
    return lib.udpw_decode(buf, len(data), f), f


frames = st.builds(
    lambda ext, fid, data, rtr: (ext, fid if ext else fid & 0x7FF, data, rtr),
    st.booleans(), st.integers(0, 0x1FFFFFFF), st.binary(min_size=0, max_size=8), st.booleans())


@settings(max_examples=300, deadline=None)
@given(frames, st.floats(min_value=0, max_value=4e9, allow_nan=False))
def test_python_can_to_c(c: tuple[Any, Any], fr: tuple[bool, int, bytes, bool], ts: float) -> None:
    ffi, lib = c
    ext, fid, data, rtr = fr
    m = can.Message(timestamp=ts, arbitration_id=fid, is_extended_id=ext, data=data,
                    is_remote_frame=False, channel=None)
    rc, f = c_decode(ffi, lib, pack_message(m))
    assert rc == lib.UDPW_OK
    assert (f.id, f.len, dbc_map.frame_bytes(f)) == (fid, len(data), data)
    assert f.flags == (1 if ext else 0)


@settings(max_examples=300, deadline=None)
@given(frames, st.floats(min_value=0, max_value=4e9, allow_nan=False))
def test_c_to_python_can(c: tuple[Any, Any], fr: tuple[bool, int, bytes, bool], ts: float) -> None:
    ffi, lib = c
    ext, fid, data, _ = fr
    f = dbc_map.frame(ffi, fid, data, 1 if ext else 0)
    out = ffi.new("uint8_t[200]")
    bits = struct.unpack("<Q", struct.pack("<d", ts))[0]
    n = lib.udpw_encode(f, bits, out, 200)
    assert n > 0
    blob = bytes(ffi.buffer(out, n))
    m = unpack_message(blob, check=True)  # exactly what python-can's receiver does
    assert (m.arbitration_id, m.is_extended_id, bytes(m.data), m.dlc) == (fid, ext, data, len(data))
    assert m.timestamp == ts and not m.is_fd and not m.is_error_frame and not m.is_remote_frame
    assert msgpack.unpackb(blob) == msgpack.unpackb(pack_message(m))


def test_flags_and_fd(c: tuple[Any, Any]) -> None:
    ffi, lib = c
    m = can.Message(arbitration_id=0x80, data=bytes(range(12)), is_fd=True, is_extended_id=False)
    rc, f = c_decode(ffi, lib, pack_message(m))
    assert rc == lib.UDPW_OK and f.flags & 8 and f.len == 8  # FD flagged, never beyond data[8]
    m = can.Message(arbitration_id=0x80, is_error_frame=True, data=b"", is_extended_id=False)
    rc, f = c_decode(ffi, lib, pack_message(m))
    assert rc == lib.UDPW_OK and f.flags & 4
    m = can.Message(arbitration_id=0x80, is_remote_frame=True, dlc=1, is_extended_id=False)
    rc, f = c_decode(ffi, lib, pack_message(m))
    assert rc == lib.UDPW_OK and f.flags & 2


@pytest.mark.parametrize("blob", [
    b"", b"\x80", b"\x81", b"\x91\x00", b"\xc0", b"hello world",
    msgpack.packb({"arbitration_id": 1}),                      # no data
    msgpack.packb({"data": b"\x01"}),                           # no id
    msgpack.packb({"arbitration_id": 1, "data": b"\x01", "dlc": 2}),   # dlc disagrees
    msgpack.packb({"arbitration_id": -1, "data": b""}),
    msgpack.packb({"arbitration_id": 1 << 30, "data": b""}),
    msgpack.packb({"arbitration_id": 1, "data": [1, 2]}),      # nested array
    msgpack.packb({"arbitration_id": 1, "data": b"", "x": {"a": 1}}),
    msgpack.packb({"arbitration_id": 1, "data": b"\x00" * 65}),
    msgpack.packb({"arbitration_id": 1, "data": b""}) + b"\x00",   # trailing byte
    msgpack.packb({1: 2, "arbitration_id": 1, "data": b""}),     # non-string key
    pack_message(can.Message(arbitration_id=5, data=b"\x01\x02"))[:-3],  # truncated
])
def test_garbage_refused(c: tuple[Any, Any], blob: bytes) -> None:
    ffi, lib = c
    rc, _ = c_decode(ffi, lib, blob)
    assert rc < 0


@settings(max_examples=500, deadline=None)
@given(st.binary(max_size=300))
def test_random_bytes_never_accepted_wrongly(c: tuple[Any, Any], blob: bytes) -> None:
    """Whatever the bytes, the decoder returns; when it accepts, msgpack agrees it is a map with
    an integer id and a bytes payload of that content."""
    ffi, lib = c
    rc, f = c_decode(ffi, lib, blob)
    if rc == lib.UDPW_OK:
        d = msgpack.unpackb(blob, raw=False, strict_map_key=False)
        assert isinstance(d, dict) and d["arbitration_id"] == f.id
        assert bytes(d["data"] if isinstance(d["data"], bytes) else d["data"].encode())[:8] == dbc_map.frame_bytes(f)
