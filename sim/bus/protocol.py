"""The cpgwalk CAN protocol as the simulator side reads it: firmware/proto/cpgwalk.dbc via cantools.

The DBC is the one description (it belongs to the firmware; the Python that reads it
lives here, with its lowest user). Everything this module knows about the wire comes from it:
message names, identifiers, lengths, signal layout, scaling and ranges, and the node table (a
servo node is the number in SERVO_CMD_<JOINT>'s COB-ID, 0x200 + node). Only CANopen's own
constants (function codes, NMT commands, heartbeat states, EMCY codes of CiA 301) are written
here; `Protocol()` checks the DBC against them and refuses a file that disagrees, with one line.

    p = Protocol()                                   # loads and checks the DBC
    msg = p.encode("SERVO_STATE_RLJ3", {"position": 0.1, ...}, saturate=True)   # -> can.Message
    d = p.decode(msg)                                # -> Decoded(name, kind, node, values) or FrameError
"""
from __future__ import annotations

import pathlib
import re
from dataclasses import dataclass
from typing import Any, Mapping

import can
import cantools

REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]
DBC_PATH = REPO_ROOT / "firmware" / "proto" / "cpgwalk.dbc"

# CiA 301 predefined connection set: COB-ID = function code + node id
FC_NMT = 0x000
FC_SYNC = 0x080
FC_EMCY = 0x080
FC_TPDO1 = 0x180
FC_RPDO1 = 0x200
FC_TPDO2 = 0x280
FC_RPDO2 = 0x300
FC_TPDO3 = 0x380
FC_SDO_TX = 0x580   # SDO server -> client
FC_SDO_RX = 0x600   # SDO client -> server
FC_HB = 0x700

NODE_IMU = 23
NODE_FOOT_R = 24
NODE_FOOT_L = 25
NODE_CTRL = 32

SYNC_MAX = 240  # CiA 301 synchronous counter overflow value

# CiA 301 NMT commands and heartbeat states
NMT_START, NMT_STOP, NMT_PREOP, NMT_RESET_NODE, NMT_RESET_COMM = 1, 2, 128, 129, 130
HB_BOOTUP, HB_STOPPED, HB_OPERATIONAL, HB_PREOP = 0, 4, 5, 127

# CiA 301 table 21 emergency error codes the simulated nodes raise
EMCY_NO_ERROR = 0x0000        # error reset
EMCY_PDO_LENGTH = 0x8210      # PDO not processed due to length error
EMCY_SYNC_LENGTH = 0x8240     # unexpected SYNC data length
EMCY_RPDO_TIMEOUT = 0x8250    # a synchronous RPDO did not arrive for the cycle
EMCY_PROTOCOL = 0x8200        # protocol error (an RPDO value outside its range)
EMCY_FOLLOWING = 0x8611       # CiA 402: following error (position far from target for long)
EMCY_CMD_ANSWER = 0xFF00      # the controller's answer to a command it did not carry out (device
                              # specific class; low byte = CTRL_DIAG_CMD.last_result, info = command)
EMCY_REG_GENERIC, EMCY_REG_COMM, EMCY_REG_PROFILE = 0x01, 0x10, 0x20

# CTRL_CMD commands (the DBC's comment on CTRL_CMD lists them; Protocol() checks)
CMD_LEARN, CMD_STOP, CMD_FREE_RUN, CMD_STORE, CMD_LOAD, CMD_RESUME, CMD_HOLD = 1, 2, 3, 4, 5, 6, 7
_CMD_NAMES = {"learn": CMD_LEARN, "stop": CMD_STOP, "free_run": CMD_FREE_RUN, "store": CMD_STORE,
              "load": CMD_LOAD, "resume": CMD_RESUME, "hold": CMD_HOLD}
# what became of a command (CTRL_DIAG_CMD.last_result; the DBC's value table, Protocol() checks)
CMD_RESULTS = ("accepted", "refused_state", "refused_unlearned", "refused_stale", "refused_arg",
               "refused_queue", "failed")


class ProtocolError(ValueError):
    """The DBC file is missing or disagrees with CANopen / the simulator (one line)."""


class FrameError(ValueError):
    """A received frame that is not a valid protocol message. `reason`: id, length, range, type."""

    def __init__(self, reason: str, frame_id: int, text: str) -> None:
        super().__init__(text)
        self.reason = reason
        self.frame_id = frame_id


def sync_next(counter: int) -> int:
    """The SYNC counter after `counter` (1..240, 240 -> 1; 0 = none yet -> 1)."""
    return 1 if counter <= 0 or counter >= SYNC_MAX else counter + 1


def sync_delta(frm: int, to: int) -> int:
    """SYNCs from `frm` to `to` in the 1..240 cycle (0 when equal; frm 0 counts as 240)."""
    a = SYNC_MAX if frm == 0 else frm
    return (to - a) % SYNC_MAX


@dataclass(frozen=True)
class Joint:
    index: int      # canonical joint index 0..21 (sim's joint order)
    name: str       # SimSpark name, e.g. "rlj3"
    node: int       # servo node id (index + 1)
    lo: float       # target range from the DBC (rad): the joint's limits rounded inwards
    hi: float


@dataclass(frozen=True)
class _Sig:
    name: str
    scale: float
    offset: float
    raw_min: int
    raw_max: int
    is_int: bool     # scale 1, offset 0: decoded as int


@dataclass(frozen=True)
class MsgInfo:
    name: str
    frame_id: int
    length: int
    kind: str       # nmt sync emcy hb servo_state servo_cmd imu_gyro imu_accel foot ctrl_status ...
    node: int       # the node the COB-ID names (0 for NMT/SYNC)
    signals: tuple[_Sig, ...]
    muxed: bool


@dataclass(frozen=True)
class Decoded:
    name: str
    kind: str
    node: int
    values: dict[str, Any]   # physical values (float; int for unscaled signals)


def _kind_of(name: str) -> str:
    for prefix, kind in (("SERVO_STATE_", "servo_state"), ("SERVO_CMD_", "servo_cmd"), ("EMCY_", "emcy"),
                         ("HB_", "hb"), ("SDO_REQ_", "sdo_req"), ("SDO_RESP_", "sdo_resp")):
        if name.startswith(prefix):
            return kind
    return {"NMT": "nmt", "SYNC": "sync", "IMU_GYRO": "imu_gyro", "IMU_ACCEL": "imu_accel",
            "FOOT_R": "foot", "FOOT_L": "foot", "CTRL_STATUS": "ctrl_status", "CTRL_DIAG": "ctrl_diag",
            "CTRL_DIAG_CMD": "ctrl_diag_cmd", "CTRL_CMD": "ctrl_cmd", "CTRL_TEACH": "ctrl_teach"}.get(name, "other")


class Protocol:
    """The DBC, loaded once, with lookup tables and checked encode/decode."""

    def __init__(self, path: str | pathlib.Path = DBC_PATH) -> None:
        self.path = pathlib.Path(path)
        try:
            self.db = cantools.database.load_file(str(self.path), strict=True)
        except FileNotFoundError:
            raise ProtocolError(f"{self.path}: protocol description (DBC) not found") from None
        except Exception as exc:  # cantools raises several kinds; all mean "not a usable DBC"
            raise ProtocolError(f"{self.path}: cannot load the DBC: {exc}".splitlines()[0]) from None
        self.by_id: dict[int, MsgInfo] = {}
        self.by_name: dict[str, MsgInfo] = {}
        self._msg: dict[str, Any] = {}
        for m in self.db.messages:
            if m.is_extended_frame:
                raise ProtocolError(f"{self.path}: {m.name}: extended identifiers are not used by the protocol")
            sigs = []
            for s in m.signals:
                if s.is_float:
                    raise ProtocolError(f"{self.path}: {m.name}.{s.name}: float signals are not supported")
                scale, offset = float(s.scale), float(s.offset)
                lo = s.minimum if s.minimum is not None else None
                hi = s.maximum if s.maximum is not None else None
                full_lo = -(1 << (s.length - 1)) if s.is_signed else 0
                full_hi = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
                rmin = full_lo if lo is None else max(full_lo, round((lo - offset) / scale))
                rmax = full_hi if hi is None else min(full_hi, round((hi - offset) / scale))
                sigs.append(_Sig(s.name, scale, offset, int(rmin), int(rmax), scale == 1.0 and offset == 0.0))
            kind = _kind_of(m.name)
            info = MsgInfo(m.name, m.frame_id, m.length, kind, self._node_of(m.frame_id, kind),
                           tuple(sigs), m.is_multiplexed())
            self.by_id[m.frame_id] = info
            self.by_name[m.name] = info
            self._msg[m.name] = m
        self._check()
        self.joints = self._joint_table()
        self.joint_names = tuple(j.name for j in self.joints)
        self.teach_bank_of = self._teach_banks()

    # ------------------------------------------------------------------ tables and checks
    @staticmethod
    def _node_of(fid: int, kind: str) -> int:
        if kind in ("nmt", "sync"):
            return 0
        if kind == "hb":
            return fid - FC_HB
        if kind == "emcy":
            return fid - FC_EMCY
        return fid & 0x7F

    def _need(self, name: str, fid: int | None = None, length: int | None = None) -> MsgInfo:
        info = self.by_name.get(name)
        if info is None:
            raise ProtocolError(f"{self.path}: message {name} missing")
        if fid is not None and info.frame_id != fid:
            raise ProtocolError(f"{self.path}: {name} has id 0x{info.frame_id:03X}, CANopen layout needs 0x{fid:03X}")
        if length is not None and info.length != length:
            raise ProtocolError(f"{self.path}: {name} has {info.length} bytes, expected {length}")
        return info

    def _check(self) -> None:
        self._need("NMT", FC_NMT)
        self._need("SYNC", FC_SYNC)
        self._need("IMU_GYRO", FC_TPDO1 + NODE_IMU)
        self._need("IMU_ACCEL", FC_TPDO2 + NODE_IMU)
        self._need("FOOT_R", FC_TPDO1 + NODE_FOOT_R)
        self._need("FOOT_L", FC_TPDO1 + NODE_FOOT_L)
        self._need("CTRL_STATUS", FC_TPDO1 + NODE_CTRL)
        self._need("CTRL_DIAG", FC_TPDO2 + NODE_CTRL)
        self._need("CTRL_CMD", FC_RPDO1 + NODE_CTRL)
        self._need("CTRL_TEACH", FC_RPDO2 + NODE_CTRL)
        self._need("CTRL_DIAG_CMD", FC_TPDO3 + NODE_CTRL, 8)
        results = self._msg["CTRL_DIAG_CMD"].get_signal_by_name("last_result").choices or {}
        if tuple(str(results.get(i)) for i in range(len(CMD_RESULTS))) != CMD_RESULTS:
            raise ProtocolError(f"{self.path}: CTRL_DIAG_CMD.last_result does not list {', '.join(CMD_RESULTS)}")
        for node in (NODE_IMU, NODE_FOOT_R, NODE_FOOT_L, NODE_CTRL):
            self._need(self.name_of(FC_EMCY + node, "EMCY"), FC_EMCY + node)
            self._need(self.name_of(FC_HB + node, "HB"), FC_HB + node, 1)
        comment = self._msg["CTRL_CMD"].comment or ""
        listed = {name: int(num) for num, name in re.findall(r"(\d+) (\w+)", comment)}
        for name, num in _CMD_NAMES.items():
            if listed.get(name) != num:
                raise ProtocolError(f"{self.path}: CTRL_CMD comment does not list command {num} {name}")

    def cycle_ms(self, name: str) -> int | None:
        """The message's GenMsgCycleTime (ms) from the DBC, None for event messages."""
        ct = self._msg[name].cycle_time
        return int(ct) if ct else None

    def name_of(self, fid: int, what: str = "message") -> str:
        info = self.by_id.get(fid)
        if info is None:
            raise ProtocolError(f"{self.path}: no {what} with id 0x{fid:03X}")
        return info.name

    def _joint_table(self) -> tuple[Joint, ...]:
        cmds = sorted((i for i in self.by_name.values() if i.kind == "servo_cmd"), key=lambda i: i.frame_id)
        joints = []
        for k, info in enumerate(cmds):
            node = info.frame_id - FC_RPDO1
            name = info.name[len("SERVO_CMD_"):].lower()
            if node != k + 1:
                raise ProtocolError(f"{self.path}: servo nodes must be 1..n without gaps, {info.name} is node {node}")
            self._need(f"SERVO_STATE_{name.upper()}", FC_TPDO1 + node, 8)
            self._need(f"EMCY_{name.upper()}", FC_EMCY + node)
            self._need(f"HB_{name.upper()}", FC_HB + node, 1)
            tgt = next(s for s in info.signals if s.name == "target")
            joints.append(Joint(k, name, node, tgt.raw_min * tgt.scale, tgt.raw_max * tgt.scale))
        if not joints:
            raise ProtocolError(f"{self.path}: no SERVO_CMD_* messages")
        return tuple(joints)

    def _teach_banks(self) -> dict[str, int]:
        m = self._msg["CTRL_TEACH"]
        out: dict[str, int] = {}
        for s in m.signals:
            if s.name.startswith("teach_") and s.multiplexer_ids:
                out[s.name[len("teach_"):]] = int(s.multiplexer_ids[0])
        unknown = set(out) - set(self.joint_names)
        if unknown:
            raise ProtocolError(f"{self.path}: CTRL_TEACH names unknown joints {sorted(unknown)}")
        return out

    def check_joint_order(self, names: tuple[str, ...] | list[str]) -> None:
        """The simulator's joint order must be the bus's node order (node = index + 1)."""
        if tuple(names) != self.joint_names:
            raise ProtocolError(f"{self.path}: servo nodes {' '.join(self.joint_names)} do not match the "
                                f"simulator's joints {' '.join(names)}")

    # ------------------------------------------------------------------ encode / decode
    def encode(self, name: str, values: Mapping[str, Any], *, saturate: bool = False,
               timestamp: float = 0.0) -> can.Message:
        """A can.Message of `name` from physical values. saturate: clamp every value into its DBC
        range first (sensors saturate; the default refuses out-of-range values with ValueError)."""
        info = self.by_name[name]
        vals = dict(values)
        if saturate:
            for s in info.signals:
                if s.name in vals:
                    v = vals[s.name]
                    lo = s.raw_min * s.scale + s.offset
                    hi = s.raw_max * s.scale + s.offset
                    vals[s.name] = lo if v < lo else hi if v > hi else v
        try:
            # saturated values are in range by construction: skip cantools' second range check
            data = self._msg[name].encode(vals, strict=not saturate)
        except Exception as exc:
            raise ValueError(f"encode {name}: {exc}") from None
        return can.Message(arbitration_id=info.frame_id, data=data, is_extended_id=False,
                           dlc=info.length, timestamp=timestamp)

    def decode(self, msg: can.Message) -> Decoded:
        """Decodes and checks a received frame: standard data frame, known id, exact length, every
        signal inside its DBC range. Raises FrameError otherwise."""
        fid = msg.arbitration_id
        if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame or msg.is_fd:
            raise FrameError("type", fid, f"frame 0x{fid:X}: extended/remote/error/FD frames are not part of the protocol")
        info = self.by_id.get(fid)
        if info is None:
            raise FrameError("id", fid, f"frame 0x{fid:03X}: unknown identifier")
        data = bytes(msg.data)
        if fid == FC_SYNC and not data:
            # CiA 301 allows SYNC without the counter byte (canopen's sync.transmit() sends it)
            return Decoded(info.name, info.kind, 0, {"counter": None})
        if len(data) != info.length:
            raise FrameError("length", fid, f"{info.name}: {len(data)} bytes, expected {info.length}")
        try:
            raw = self._msg[info.name].decode(data, decode_choices=False, scaling=False)
        except Exception as exc:
            raise FrameError("range", fid, f"{info.name}: cannot decode: {exc}") from None
        values: dict[str, Any] = {}
        for s in info.signals:
            if s.name not in raw:
                continue  # another multiplexer value's signal
            r = int(raw[s.name])
            if r < s.raw_min or r > s.raw_max:
                raise FrameError("range", fid, f"{info.name}.{s.name}: raw {r} outside [{s.raw_min}, {s.raw_max}]")
            values[s.name] = r if s.is_int else r * s.scale + s.offset
        return Decoded(info.name, info.kind, info.node, values)

    # ------------------------------------------------------------------ controller-side helpers
    def command_code(self, name: str) -> int:
        try:
            return _CMD_NAMES[name]
        except KeyError:
            raise ValueError(f"unknown controller command {name!r} (one of {', '.join(_CMD_NAMES)})") from None

    def teach_frames(self, counter: int, sample: Mapping[str, float]) -> list[can.Message]:
        """CTRL_TEACH frames carrying `sample` (joint -> rad, inside the limits), one per bank that
        holds one of its joints; the other slots of a bank carry 0."""
        banks: dict[int, dict[str, float]] = {}
        for j, v in sample.items():
            if j not in self.teach_bank_of:
                raise ValueError(f"teacher joint {j!r} is not carried by CTRL_TEACH")
            banks.setdefault(self.teach_bank_of[j], {})[f"teach_{j}"] = v
        out = []
        for b in sorted(banks):
            vals: dict[str, Any] = {"bank": b, "counter": counter}
            for j, bb in self.teach_bank_of.items():
                if bb == b:
                    vals[f"teach_{j}"] = banks[b].get(f"teach_{j}", 0.0)
            out.append(self.encode("CTRL_TEACH", vals, saturate=True))
        return out
