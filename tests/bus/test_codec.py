"""The C codec (firmware/proto) against cantools with the same DBC: every message encodes and
decodes identically, over random and edge signal values, and every malformed frame is refused."""
from __future__ import annotations

from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.bus import dbc_map
from tests.bus.codec_ffi import load

DB = dbc_map.load_db()
MESSAGES = sorted(DB.messages, key=lambda m: m.frame_id)
SETTINGS = settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module")
def codec() -> tuple[Any, Any]:
    return load()


def edge_ints(lo: int, hi: int) -> st.SearchStrategy[int]:
    """Integers in [lo, hi], with the edges and their neighbours drawn often."""
    edges = sorted({v for v in (lo, lo + 1, hi - 1, hi, 0, -1, 1) if lo <= v <= hi})
    return st.one_of(st.sampled_from(edges), st.integers(lo, hi))


def signal_values(msg: Any) -> st.SearchStrategy[dict[str, int]]:
    """Raw values for every signal of msg (for a multiplexed message: of one multiplexer value)."""
    if not msg.is_multiplexed():
        return st.fixed_dictionaries({s.name: edge_ints(*dbc_map.raw_range(s)) for s in msg.signals})
    tree = msg.signal_tree
    (mux_name,) = [k for node in tree if isinstance(node, dict) for k in node]
    mux_map = [node for node in tree if isinstance(node, dict)][0][mux_name]
    plain = [n for n in tree if isinstance(n, str)]

    def for_bank(bank: int) -> st.SearchStrategy[dict[str, int]]:
        sigs = {n: edge_ints(*dbc_map.raw_range(msg.get_signal_by_name(n))) for n in plain + mux_map[bank]}
        return st.fixed_dictionaries(sigs).map(lambda d: {**d, mux_name: bank})

    return st.sampled_from(sorted(mux_map)).flatmap(for_bank)


def test_dbc_covers_the_protocol() -> None:
    # 22 servos x (TPDO, RPDO, EMCY, HB) + IMU (2 + EMCY + HB) + 2 feet (1 + EMCY + HB)
    # + controller (status, diag, command diag, cmd, teach, EMCY, HB) + NMT + SYNC
    # + 22 servos x (SDO request, SDO response)
    assert len(MESSAGES) == 22 * 4 + 4 + 2 * 3 + 7 + 2 + 22 * 2
    ids = [m.frame_id for m in MESSAGES]
    assert len(set(ids)) == len(ids)
    for m in MESSAGES:
        assert m.frame_id <= 0x7FF and not m.is_extended_frame and m.length <= 8
        for s in m.signals:
            assert s.byte_order == "little_endian" and s.offset == 0


def test_joint_table_equals_dbc_limits(codec: tuple[Any, Any]) -> None:
    ffi, lib = codec
    slots = dbc_map.teach_slots(DB)
    teach = DB.get_message_by_name("CTRL_TEACH")
    for j in range(22):
        name = ffi.string(lib.proto_joint_name(j)).decode()
        assert lib.proto_joint_index(name.encode()) == j
        target = DB.get_message_by_name(f"SERVO_CMD_{name.upper()}").get_signal_by_name("target")
        assert DB.get_message_by_name(f"SERVO_CMD_{name.upper()}").frame_id == 0x200 + j + 1
        lo, hi = lib.proto_joint_lo(j), lib.proto_joint_hi(j)
        assert (lo, hi) == dbc_map.raw_range(target)
        assert (lo, hi) == dbc_map.raw_range(teach.get_signal_by_name(f"teach_{name}"))
        assert slots[f"teach_{name}"] == (j // 3, j % 3)
    assert lib.proto_joint_name(22) == ffi.NULL and lib.proto_joint_index(b"xx") == -1


def test_every_identifier(codec: tuple[Any, Any]) -> None:
    """All 2048 standard ids: the DBC's decode (right length), every other id is refused as
    unknown, and a wrong length is refused as such."""
    ffi, lib = codec
    known = {m.frame_id: m for m in MESSAGES}
    out = ffi.new("proto_msg_t *")
    for fid in range(0x800):
        for n in range(9):
            rc = lib.proto_decode(dbc_map.frame(ffi, fid, bytes(n)), out)
            if fid not in known:
                assert rc == lib.PROTO_E_ID, hex(fid)
            elif n != known[fid].length:
                assert rc == lib.PROTO_E_LEN, (hex(fid), n)
            else:
                assert rc in (lib.PROTO_OK, lib.PROTO_E_RANGE), hex(fid)
    for flag in (1, 2, 4, 8):  # extended, remote, error, FD
        assert lib.proto_decode(dbc_map.frame(ffi, 0x80, b"\x01", flag), out) == lib.PROTO_E_ID
    assert lib.proto_decode(dbc_map.frame(ffi, 0x1000 | 0x80, b"\x01"), out) == lib.PROTO_E_ID


@pytest.mark.parametrize("msg", MESSAGES, ids=lambda m: m.name)
def test_encode_decode_identical_to_cantools(codec: tuple[Any, Any], msg: Any) -> None:
    ffi, lib = codec

    @SETTINGS
    @given(signal_values(msg))
    def check(values: dict[str, int]) -> None:
        want = msg.encode(values, scaling=False, strict=False)
        # C encode of the same values gives the same bytes
        f = ffi.new("proto_frame_t *")
        assert lib.proto_encode(dbc_map.to_c(ffi, lib, DB, msg, values), f) == lib.PROTO_OK
        assert f.id == msg.frame_id and f.flags == 0
        assert dbc_map.frame_bytes(f) == want
        # C decode of cantools' bytes gives the values back
        out = ffi.new("proto_msg_t *")
        assert lib.proto_decode(dbc_map.frame(ffi, msg.frame_id, want), out) == lib.PROTO_OK
        assert dbc_map.from_c(DB, msg, out) == values
        assert msg.decode(dbc_map.frame_bytes(f), decode_choices=False, scaling=False) == values

    check()


@pytest.mark.parametrize("msg", MESSAGES, ids=lambda m: m.name)
def test_decode_of_any_payload(codec: tuple[Any, Any], msg: Any) -> None:
    """Random payloads: the C decoder accepts exactly when every signal cantools reads lies
    inside the DBC's range, and then reads the same values."""
    ffi, lib = codec

    @SETTINGS
    @given(st.binary(min_size=msg.length, max_size=msg.length))
    def check(data: bytes) -> None:
        try:
            raw = msg.decode(data, decode_choices=False, scaling=False)
        except Exception:  # a multiplexer value the DBC does not define
            raw = None
        ok = raw is not None and all(
            dbc_map.raw_range(msg.get_signal_by_name(k))[0] <= v <= dbc_map.raw_range(msg.get_signal_by_name(k))[1]
            for k, v in raw.items())
        out = ffi.new("proto_msg_t *")
        rc = lib.proto_decode(dbc_map.frame(ffi, msg.frame_id, data), out)
        assert rc == (lib.PROTO_OK if ok else lib.PROTO_E_RANGE)
        if ok:
            assert dbc_map.from_c(DB, msg, out) == raw

    check()


@pytest.mark.parametrize("msg", [m for m in MESSAGES if any(
    dbc_map.raw_range(s) != (0, (1 << s.length) - 1) and not s.is_signed or
    s.is_signed and dbc_map.raw_range(s) != (-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1)
    for s in m.signals)], ids=lambda m: m.name)
def test_encode_refuses_out_of_range(codec: tuple[Any, Any], msg: Any) -> None:
    """A value just outside a signal's DBC range is refused by the encoder (nothing written)."""
    ffi, lib = codec
    values = msg.decode(bytes(msg.length), decode_choices=False, scaling=False)
    for k in values:  # start from an in-range message: every signal at its minimum
        values[k] = dbc_map.raw_range(msg.get_signal_by_name(k))[0] if k != "bank" else 0
    if msg.is_multiplexed():
        values = {k: v for k, v in values.items()}
    f = ffi.new("proto_frame_t *")
    assert lib.proto_encode(dbc_map.to_c(ffi, lib, DB, msg, values), f) == lib.PROTO_OK
    tested = 0
    for k in list(values):
        s = msg.get_signal_by_name(k)
        lo, hi = dbc_map.raw_range(s)
        tlo, thi = ((-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1) if s.is_signed
                    else (0, (1 << s.length) - 1))
        for bad in (lo - 1, hi + 1):
            if tlo <= bad <= thi and s.length >= 8:  # representable in the C field
                g = ffi.new("proto_frame_t *")
                g.id = 0x7FF
                assert lib.proto_encode(dbc_map.to_c(ffi, lib, DB, msg, {**values, k: bad}), g) == lib.PROTO_E_RANGE, k
                assert g.id == 0x7FF  # untouched
                tested += 1
    assert tested > 0


def test_sync_counter_arithmetic(codec: tuple[Any, Any]) -> None:
    _, lib = codec
    for c in range(0, 256):
        want = 1 if c in (0,) or c >= 240 else c + 1
        assert lib.proto_sync_next(c) == want
    for a in range(1, 241):
        for b in range(1, 241):
            assert lib.proto_sync_delta(a, b) == (b - a) % 240
        assert lib.proto_sync_delta(a, 0) == 0 and lib.proto_sync_delta(a, 241) == 0
    assert lib.proto_sync_delta(0, 1) == 1


def test_encode_rejects_bad_kind_and_node(codec: tuple[Any, Any]) -> None:
    ffi, lib = codec
    m = ffi.new("proto_msg_t *")
    f = ffi.new("proto_frame_t *")
    m.kind = lib.PROTO_MSG_COUNT
    assert lib.proto_encode(m, f) == lib.PROTO_E_KIND
    m.kind = lib.PROTO_MSG_SERVO_STATE
    for node in (0, 23, 32, 127):
        m.node = node
        assert lib.proto_encode(m, f) == lib.PROTO_E_NODE
    m.kind = lib.PROTO_MSG_HEARTBEAT
    m.node = 26
    assert lib.proto_encode(m, f) == lib.PROTO_E_NODE
