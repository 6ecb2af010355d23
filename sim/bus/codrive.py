"""The CANopen device side of a simulated drive: its object dictionary, loaded from
firmware/proto/cpgwalk_drive.eds by the canopen library's parser, its SDO server (the canopen
library's `SdoServer` on a `LocalNode`: expedited and segmented transfers, abort codes), and its
PDO mapping objects, which decide what its PDOs carry.

No thread and no python-can notifier: `CoDevice.sdo_request(data)` is fed one request frame and
returns the response frames (the library's server "sends" into a list), so lockstep stays
deterministic. The live values (statusword, actual position, ...) come from read callbacks into
the drive (`sim/bus/nodes.py: ServoNode`), writes to 0x6040/0x6060/0x1017/PDO objects go through
write callbacks that check them (CiA 301/402 abort codes) before the library stores them.

The hot path does not touch the library: a PDO is packed/unpacked with a `struct` layout that is
rebuilt only when its mapping is written (`PdoPlan`).
"""
from __future__ import annotations

import dataclasses
import functools
import struct
from typing import Any, Callable, Optional

import canopen
from canopen.objectdictionary import ODVariable
from canopen.sdo import SdoAbortedError

from sim.bus.eds import DRIVE_EDS

# CiA 301 SDO abort codes used here
ABORT_UNSUPPORTED = 0x06010000
ABORT_READ_ONLY = 0x06010002
ABORT_NOT_MAPPABLE = 0x06040041
ABORT_PDO_LENGTH = 0x06040042
ABORT_INCOMPATIBLE = 0x06040043
ABORT_VALUE_RANGE = 0x06090030
ABORT_STATE = 0x08000022       # data cannot be transferred because of the present device state
PDO_INVALID = 0x80000000

_FMT = {(8, True): "b", (16, True): "h", (32, True): "i", (8, False): "B", (16, False): "H", (32, False): "I"}


@functools.lru_cache(maxsize=4)
def drive_od(path: str = str(DRIVE_EDS)) -> canopen.ObjectDictionary:
    """The drive's object dictionary, parsed once (node id unresolved: $NODEID defaults are filled
    per node by CoDevice)."""
    return canopen.import_od(path, None)


@dataclasses.dataclass(frozen=True)
class PdoPlan:
    """One PDO as its mapping objects say: COB-ID, valid, entries (index, subindex, bits, signed)."""
    cob_id: int
    valid: bool
    trans_type: int
    entries: tuple[tuple[int, int, int, bool], ...]
    fmt: str                 # struct format of the payload ("<" + one code per entry)
    length: int              # bytes

    def unpack(self, data: bytes) -> list[tuple[int, int, int]]:
        """(index, subindex, raw value) of each entry of a received PDO."""
        vals = struct.unpack(self.fmt, data[:self.length])
        return [(e[0], e[1], v) for e, v in zip(self.entries, vals)]

    def pack(self, values: list[int]) -> bytes:
        return struct.pack(self.fmt, *values)


class _Collect:
    """Stands in for canopen's Network towards the SDO server: the responses go into a list."""

    def __init__(self) -> None:
        self.out: list[tuple[int, bytes]] = []

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        self.out.append((can_id, bytes(data)))


class CoDevice:
    """Object dictionary + SDO server + PDO plans of one drive with node id `node_id`.

    read(index, sub) -> raw value or None (then the stored value is used), the drive's live data;
    on_write(index, sub, raw): a checked write took effect (the drive reacts: controlword, mode,
    heartbeat time). Both may raise SdoAbortedError to refuse."""

    def __init__(self, node_id: int, read: Callable[[int, int], Optional[int]],
                 on_write: Callable[[int, int, int], None], od: Optional[canopen.ObjectDictionary] = None) -> None:
        self.node_id = node_id
        self.od = od if od is not None else drive_od()
        self.local = canopen.LocalNode(node_id, self.od)
        self._net = _Collect()
        self.local.sdo.network = self._net          # the library's server, frames into a list
        self._read, self._on_write = read, on_write
        # the library's NMT slave would start a heartbeat thread on a 0x1017 write: the drive
        # produces its heartbeat itself, on simulated time, so only our callbacks stay
        self.local._read_callbacks = [self._read_cb]
        self.local._write_callbacks = [self._write_cb]
        self.reset_communication()

    # ------------------------------------------------------------------ NMT resets
    def reset_communication(self) -> None:
        """CiA 301 reset communication: the communication objects (0x1000..0x1FFF) back to their
        defaults ($NODEID resolved), PDO plans rebuilt."""
        for index in list(self.local.data_store):
            if index < 0x2000:
                del self.local.data_store[index]
        for obj in self.od.values():
            if obj.index >= 0x2000:
                continue
            for var in (obj.values() if not isinstance(obj, ODVariable) else [obj]):
                if var.relative and isinstance(var.default_raw, str):
                    raw = int(var.default_raw.replace("$NODEID", "").lstrip("+"), 0) + self.node_id
                    self.local.data_store.setdefault(var.index, {})[var.subindex] = var.encode_raw(raw)
        self.rpdo = [self._plan(0x1400 + k, 0x1600 + k) for k in range(2)]
        self.tpdo = [self._plan(0x1800 + k, 0x1A00 + k) for k in range(2)]

    def reset_application(self) -> None:
        """CiA 301 reset node: every object back to its default."""
        self.local.data_store.clear()
        self.reset_communication()

    # ------------------------------------------------------------------ SDO
    def sdo_request(self, data: bytes) -> list[tuple[int, bytes]]:
        """One SDO request (COB-ID 0x600 + node); returns the response frames (COB-ID, data)."""
        self._net.out = []
        if len(data) != 8:
            return []      # CiA 301: an SDO frame has 8 bytes; a shorter one is not a request
        self.local.sdo.on_request(0x600 + self.node_id, bytearray(data), 0.0)
        return self._net.out

    def get(self, index: int, sub: int = 0) -> int:
        """A value as an SDO upload would read it (raw integer)."""
        obj = self.od[index] if isinstance(self.od[index], ODVariable) else self.od[index][sub]
        return int(obj.decode_raw(self.local.get_data(index, sub)))

    def stored(self, index: int, sub: int = 0) -> int:
        """The stored (or default) value, without the live read callbacks."""
        obj = self.od[index] if isinstance(self.od[index], ODVariable) else self.od[index][sub]
        try:
            return int(obj.decode_raw(self.local.data_store[index][sub]))
        except KeyError:
            return int(obj.default or 0)

    def _read_cb(self, index: int, subindex: int, od: Any) -> Optional[int]:
        return self._read(index, subindex)

    def _write_cb(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        raw = int(od.decode_raw(data)) if od.data_type in canopen.objectdictionary.NUMBER_TYPES else 0
        if 0x1400 <= index <= 0x1401 or 0x1800 <= index <= 0x1801:
            self._check_comm(index, subindex, raw)
        elif 0x1600 <= index <= 0x1601 or 0x1A00 <= index <= 0x1A01:
            self._check_map(index, subindex, raw)
        if od.min is not None and raw < od.min or od.max is not None and raw > od.max:
            raise SdoAbortedError(ABORT_VALUE_RANGE)
        self._on_write(index, subindex, raw)
        if 0x1400 <= index <= 0x1BFF:
            # the library stores after the callbacks: rebuild the plan with the new value in place
            self.local.data_store.setdefault(index, {})[subindex] = bytes(data)
            self.rpdo = [self._plan(0x1400 + k, 0x1600 + k) for k in range(2)]
            self.tpdo = [self._plan(0x1800 + k, 0x1A00 + k) for k in range(2)]

    def _check_comm(self, index: int, sub: int, raw: int) -> None:
        cob = self.stored(index, 1)
        if sub == 1 and not (cob & PDO_INVALID) and not (raw & PDO_INVALID) and (raw & 0x7FF) != (cob & 0x7FF):
            raise SdoAbortedError(ABORT_INCOMPATIBLE)   # CiA 301: change the COB-ID only while invalid
        if sub == 2 and not 1 <= raw <= 240:
            raise SdoAbortedError(ABORT_VALUE_RANGE)    # synchronous (every n-th SYNC) only

    def _check_map(self, index: int, sub: int, raw: int) -> None:
        comm = index - 0x200
        if not self.stored(comm, 1) & PDO_INVALID:
            raise SdoAbortedError(ABORT_STATE)           # CiA 301: map only an invalid PDO
        if sub == 0:
            if raw > 8:
                raise SdoAbortedError(ABORT_VALUE_RANGE)
            bits = 0
            for k in range(1, raw + 1):
                bits += self._mappable(self.stored(index, k), rx=index < 0x1A00)
            if bits > 64:
                raise SdoAbortedError(ABORT_PDO_LENGTH)
        else:
            if self.stored(index, 0) != 0:
                raise SdoAbortedError(ABORT_STATE)       # CiA 301: sub 0 must be 0 while entries change
            if raw:
                self._mappable(raw, rx=index < 0x1A00)

    def _mappable(self, entry: int, rx: bool) -> int:
        index, sub, bits = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
        try:
            obj = self.od[index] if isinstance(self.od[index], ODVariable) else self.od[index][sub]
        except KeyError:
            raise SdoAbortedError(ABORT_NOT_MAPPABLE) from None
        if not obj.pdo_mappable or len(obj) != bits or (rx and not obj.writable) or (not rx and not obj.readable):
            raise SdoAbortedError(ABORT_NOT_MAPPABLE)
        return bits

    # ------------------------------------------------------------------ PDO plans
    def _plan(self, comm: int, mapping: int) -> PdoPlan:
        cob = self.stored(comm, 1)
        n = self.stored(mapping, 0)
        entries = []
        for k in range(1, n + 1):
            e = self.stored(mapping, k)
            index, sub, bits = e >> 16, (e >> 8) & 0xFF, e & 0xFF
            obj = self.od[index] if isinstance(self.od[index], ODVariable) else self.od[index][sub]
            entries.append((index, sub, bits, obj.data_type in canopen.objectdictionary.SIGNED_TYPES))
        fmt = "<" + "".join(_FMT[(b, s)] for _, _, b, s in entries)
        return PdoPlan(cob & 0x7FF, not cob & PDO_INVALID and n > 0, self.stored(comm, 2), tuple(entries), fmt,
                       sum(b for _, _, b, _ in entries) // 8)
