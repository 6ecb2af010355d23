"""Maps the DBC's messages and signals (cantools, raw values) to and from the C codec's
proto_msg_t (through the cffi module of tests/bus/codec_ffi.py). Used by the codec tests."""
from __future__ import annotations

import pathlib
from typing import Any

import cantools

ROOT = pathlib.Path(__file__).resolve().parents[2]
DBC = ROOT / "firmware" / "proto" / "cpgwalk.dbc"

_BITS = {
    "SERVO_STATE": ("status", ["enabled", "fault", "target_reached", "limit_active"]),
    "SERVO_CMD": ("control", ["enable", "hold", "fault_reset"]),
}
_FIELDS = {
    "NMT": ("nmt", ["command", "node"]),
    "SYNC": ("sync", ["counter"]),
    "EMCY": ("emcy", ["error_code", "error_register", "info", "counter"]),
    "HB": ("hb", ["state"]),
    "SERVO_STATE": ("servo_state", ["position", "velocity", "effort", "counter"]),
    "SERVO_CMD": ("servo_cmd", ["target", "counter"]),
    "IMU_GYRO": ("vec3", ["x", "y", "z", "counter"]),
    "IMU_ACCEL": ("vec3", ["x", "y", "z", "counter"]),
    "FOOT": ("foot", ["force_z", "cop_x", "cop_y", "contact", "counter"]),
    "CTRL_STATUS": ("status", ["mode", "stage", "teacher_needed", "hold", "omega", "k", "error", "counter"]),
    "CTRL_DIAG": ("diag", ["rx_malformed", "rx_lost", "rx_duplicate", "overflow", "counter"]),
    "CTRL_DIAG_CMD": ("diag_cmd", ["refused_state", "refused_unlearned", "refused_stale", "refused_arg",
                                   "refused_queue", "failed", "last_command", "last_result", "learned",
                                   "stopping", "counter"]),
    "CTRL_CMD": ("cmd", ["command", "arg", "counter"]),
    "CTRL_TEACH": ("teach", ["bank", "counter"]),
    "SDO_REQ": ("sdo", ["command", "index", "subindex", "data"]),
    "SDO_RESP": ("sdo", ["command", "index", "subindex", "data"]),
}
_KIND = {
    "NMT": "PROTO_MSG_NMT", "SYNC": "PROTO_MSG_SYNC", "EMCY": "PROTO_MSG_EMCY", "HB": "PROTO_MSG_HEARTBEAT",
    "SERVO_STATE": "PROTO_MSG_SERVO_STATE", "SERVO_CMD": "PROTO_MSG_SERVO_CMD",
    "IMU_GYRO": "PROTO_MSG_IMU_GYRO", "IMU_ACCEL": "PROTO_MSG_IMU_ACCEL", "FOOT": "PROTO_MSG_FOOT",
    "CTRL_STATUS": "PROTO_MSG_CTRL_STATUS", "CTRL_DIAG": "PROTO_MSG_CTRL_DIAG",
    "CTRL_DIAG_CMD": "PROTO_MSG_CTRL_DIAG_CMD",
    "CTRL_CMD": "PROTO_MSG_CTRL_CMD", "CTRL_TEACH": "PROTO_MSG_CTRL_TEACH",
    "SDO_REQ": "PROTO_MSG_SDO_REQ", "SDO_RESP": "PROTO_MSG_SDO_RESP",
}


def load_db() -> cantools.database.Database:
    return cantools.database.load_file(str(DBC), strict=True)


def family(name: str) -> str:
    """The message family (the C kind) of a DBC message name."""
    for fam in ("SERVO_STATE", "SERVO_CMD", "IMU_GYRO", "IMU_ACCEL", "CTRL_STATUS", "CTRL_DIAG_CMD",
                "CTRL_DIAG", "CTRL_CMD", "CTRL_TEACH", "SDO_REQ", "SDO_RESP", "EMCY", "HB", "FOOT", "NMT", "SYNC"):
        exact = fam.startswith("CTRL_")  # CTRL_DIAG_CMD is not a CTRL_DIAG
        if name == fam or (not exact and name.startswith(fam + "_")) or (fam == "FOOT" and name.startswith("FOOT")):
            return fam
    raise KeyError(name)


def raw_range(sig: Any) -> tuple[int, int]:
    """The DBC [min, max] of a signal in raw integers (offsets are 0 throughout)."""
    assert sig.offset == 0
    return round(sig.minimum / sig.scale), round(sig.maximum / sig.scale)


def teach_slots(db: cantools.database.Database) -> dict[str, tuple[int, int]]:
    """teach_<joint> signal -> (bank, slot), from the DBC's multiplexing and start bits."""
    msg = db.get_message_by_name("CTRL_TEACH")
    out = {}
    for sig in msg.signals:
        if sig.name.startswith("teach_"):
            (bank,) = sig.multiplexer_ids
            out[sig.name] = (bank, (sig.start - 16) // 16)
    return out


def node_of(msg: Any) -> int:
    fam = family(msg.name)
    return 0 if fam in ("NMT", "SYNC") else msg.frame_id & 0x7F


def to_c(ffi: Any, lib: Any, db: cantools.database.Database, msg: Any, values: dict[str, int]) -> Any:
    """A proto_msg_t holding the raw signal values of one DBC message."""
    fam = family(msg.name)
    m = ffi.new("proto_msg_t *")
    m.kind = getattr(lib, _KIND[fam])
    m.node = node_of(msg)
    union, fields = _FIELDS[fam]
    u = getattr(m.u, union)
    for f in fields:
        setattr(u, f, values[f])
    if fam in _BITS:
        field, bits = _BITS[fam]
        setattr(u, field, sum(values[b] << i for i, b in enumerate(bits)))
    if fam == "CTRL_TEACH":
        slots = teach_slots(db)
        for s in range(3):
            u.q[s] = 0
        for name, v in values.items():
            if name.startswith("teach_"):
                bank, slot = slots[name]
                u.q[slot] = v
    return m


def from_c(db: cantools.database.Database, msg: Any, m: Any) -> dict[str, int]:
    """The raw signal values a decoded proto_msg_t holds, named as in the DBC."""
    fam = family(msg.name)
    union, fields = _FIELDS[fam]
    u = getattr(m.u, union)
    out = {f: int(getattr(u, f)) for f in fields}
    if fam in _BITS:
        field, bits = _BITS[fam]
        word = int(getattr(u, field))
        out.update({b: (word >> i) & 1 for i, b in enumerate(bits)})
    if fam == "CTRL_TEACH":
        for name, (bank, slot) in teach_slots(db).items():
            if bank == out["bank"]:
                out[name] = int(u.q[slot])
    return out


def frame(ffi: Any, frame_id: int, data: bytes, flags: int = 0) -> Any:
    f = ffi.new("proto_frame_t *")
    f.id = frame_id
    f.len = len(data)
    f.flags = flags
    for i, b in enumerate(data[:8]):
        f.data[i] = b
    return f


def frame_bytes(f: Any) -> bytes:
    return bytes(f.data[i] for i in range(f.len))
