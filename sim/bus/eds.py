"""The EDS files (CiA 306) of the cpgwalk drive and controller, generated from the DBC.

    python -m sim.bus.eds            # writes firmware/proto/cpgwalk_drive.eds and cpgwalk_ctrl.eds
    python -m sim.bus.eds --check    # exit 1 (one line per file) if a committed EDS is not current

The DBC (`firmware/proto/cpgwalk.dbc`) is the one description of the wire; the EDS says the same
PDOs in CANopen's terms. Every PDO of a node becomes mapping entries, one object per byte-aligned
group of DBC signals, in the order of their start bits:
- a signal of 8, 16 or 32 bits starting on a byte boundary is one object of that width
  (INTEGERn or UNSIGNEDn after the signal's sign), its raw DBC range as LowLimit/HighLimit;
- the single-bit (or few-bit) signals sharing one byte are one UNSIGNED8 object whose
  description names the bits.
Object indices are manufacturer specific (firmware/proto/README.md, "CANopen objects"):
RPDOn entry i is 0x2000 + 0x10 (n - 1) + i, TPDOn entry i is 0x2100 + 0x10 (n - 1) + i, sub 0.
The drive adds the standard CiA 402 objects (0x6040 controlword ... 0x6502), all SDO-readable and
mappable into its spare PDOs (RPDO2/TPDO2, disabled by default), and the CiA 301 communication
objects. One drive EDS serves all 22 drives ($NODEID in the COB-IDs); a joint's own limits live
in 0x607D (software position limit), which the simulated drive sets from its joint.
"""
from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys
from typing import Any, Iterable, Optional

import cantools

from sim.bus.protocol import DBC_PATH, REPO_ROOT

EDS_DIR = REPO_ROOT / "firmware" / "proto"
DRIVE_EDS = EDS_DIR / "cpgwalk_drive.eds"
CTRL_EDS = EDS_DIR / "cpgwalk_ctrl.eds"

# CiA 301 data type codes
BOOLEAN, INTEGER8, INTEGER16, INTEGER32, UNSIGNED8, UNSIGNED16, UNSIGNED32 = 0x1, 0x2, 0x3, 0x4, 0x5, 0x6, 0x7
VISIBLE_STRING = 0x9
VAR, ARRAY, RECORD = 0x7, 0x8, 0x9
_TYPE = {(8, True): INTEGER8, (16, True): INTEGER16, (32, True): INTEGER32,
         (8, False): UNSIGNED8, (16, False): UNSIGNED16, (32, False): UNSIGNED32}

# facts of the devices that are not in the DBC
SYNC_OVERFLOW = 240            # CiA 301 0x1019: the SYNC counter runs 1..240 (DBC: SYNC.counter)
DRIVE_DEVICE_TYPE = 0x00020192  # CiA 402 (0x192), additional information 2: servo drive
CSP_MODE = 8
CSP_SUPPORTED = 1 << 7         # 0x6502 bit 7: cyclic synchronous position
VENDOR_ID = 0x00000000         # no CiA vendor id: a simulated device
PRODUCT_DRIVE, PRODUCT_CTRL = 0x43504744, 0x43504743   # "CPGD", "CPGC"
REVISION = 0x00010000


@dataclasses.dataclass(frozen=True)
class Entry:
    """One mapped object: a byte-aligned group of DBC signals."""
    index: int
    bits: int
    signed: bool
    names: tuple[str, ...]      # DBC signal names (several for a byte of bits)
    start: int                  # start bit in the frame
    lo: int                     # raw range (for a byte of bits: 0..255)
    hi: int
    text: str                   # description: what the DBC says of the signals

    @property
    def data_type(self) -> int:
        return _TYPE[(self.bits, self.signed)]


@dataclasses.dataclass(frozen=True)
class Pdo:
    kind: str                   # "rpdo" or "tpdo"
    number: int                 # 1..
    cob: int                    # COB-ID offset from the node id (0x180 TPDO1 ...)
    message: str                # DBC message name (of node 1 for the drive)
    length: int
    entries: tuple[Entry, ...]


def _raw_range(sig: Any) -> tuple[int, int]:
    full_lo = -(1 << (sig.length - 1)) if sig.is_signed else 0
    full_hi = (1 << (sig.length - 1)) - 1 if sig.is_signed else (1 << sig.length) - 1
    lo = full_lo if sig.minimum is None else max(full_lo, round(sig.minimum / sig.scale))
    hi = full_hi if sig.maximum is None else min(full_hi, round(sig.maximum / sig.scale))
    return int(lo), int(hi)


def _describe(sig: Any) -> str:
    unit = f" {sig.unit}" if sig.unit else ""
    return f"{sig.name}" + (f" ({sig.scale:g}{unit}/bit)" if sig.scale != 1 or sig.unit else "")


def pdo_entries(messages: Iterable[Any], base: int) -> tuple[Entry, ...]:
    """The mapping entries of one PDO: the union of the layouts of `messages` (the same PDO of
    several nodes, or the values of a multiplexer), which must agree bit for bit."""
    slots: dict[int, list[Any]] = {}
    for m in messages:
        for s in m.signals:
            if s.byte_order != "little_endian" or s.offset != 0:
                raise ValueError(f"{m.name}.{s.name}: only little-endian signals without offset map to objects")
            slots.setdefault(s.start, []).append(s)
    for start, sigs in slots.items():
        if len({(s.length, s.is_signed, s.scale) for s in sigs}) != 1:
            raise ValueError(f"signals at bit {start} differ between messages: {', '.join(sorted({s.name for s in sigs}))}")
    starts = sorted(slots)
    entries: list[Entry] = []
    i = 0
    while i < len(starts):
        s0 = slots[starts[i]][0]
        if s0.start % 8 == 0 and s0.length in (8, 16, 32):
            lo = min(_raw_range(s)[0] for s in slots[starts[i]])
            hi = max(_raw_range(s)[1] for s in slots[starts[i]])
            names = tuple(sorted({s.name for s in slots[starts[i]]}))
            entries.append(Entry(base + len(entries) + 1, s0.length, bool(s0.is_signed), names, s0.start, lo, hi,
                                 _describe(s0) if len(names) == 1 else f"{' / '.join(names)} ({_describe(s0)})"))
            i += 1
            continue
        byte = s0.start // 8
        group = []
        while i < len(starts) and starts[i] // 8 == byte:
            s = slots[starts[i]][0]
            if s.start + s.length > 8 * (byte + 1) or s.length >= 8:
                raise ValueError(f"signal {s.name} crosses a byte; it cannot share an object")
            group.append(s)
            i += 1
        names = tuple(s.name for s in group)
        text = "bits: " + ", ".join(f"{s.name} (bit {s.start - 8 * byte}" + (f", {s.length} bits)" if s.length > 1 else ")")
                                    for s in group)
        entries.append(Entry(base + len(entries) + 1, 8, False, names, 8 * byte, 0, 255, text))
    return tuple(entries)


def _pdo(db: Any, kind: str, number: int, cob: int, names: list[str]) -> Pdo:
    msgs = [db.get_message_by_name(n) for n in names]
    if len({m.length for m in msgs}) != 1:
        raise ValueError(f"{names[0]}: the PDO's messages differ in length")
    base = (0x2000 if kind == "rpdo" else 0x2100) + 0x10 * (number - 1)
    label = names[0] if len(names) == 1 else names[0].rsplit("_", 1)[0] + "_<joint>"
    return Pdo(kind, number, cob, label, msgs[0].length, pdo_entries(msgs, base))


def drive_pdos(db: Any) -> tuple[Pdo, ...]:
    servos = sorted((m for m in db.messages if m.name.startswith("SERVO_CMD_")), key=lambda m: m.frame_id)
    joints = [m.name[len("SERVO_CMD_"):] for m in servos]
    return (_pdo(db, "rpdo", 1, 0x200, [f"SERVO_CMD_{j}" for j in joints]),
            _pdo(db, "tpdo", 1, 0x180, [f"SERVO_STATE_{j}" for j in joints]))


def ctrl_pdos(db: Any) -> tuple[Pdo, ...]:
    return (_pdo(db, "rpdo", 1, 0x200, ["CTRL_CMD"]), _pdo(db, "rpdo", 2, 0x300, ["CTRL_TEACH"]),
            _pdo(db, "tpdo", 1, 0x180, ["CTRL_STATUS"]), _pdo(db, "tpdo", 2, 0x280, ["CTRL_DIAG"]),
            _pdo(db, "tpdo", 3, 0x380, ["CTRL_DIAG_CMD"]))


# ---------------------------------------------------------------------------- EDS writing
class _Eds:
    def __init__(self) -> None:
        self.objects: dict[int, list[tuple[str, dict[str, str]]]] = {}

    def var(self, index: int, name: str, dtype: int, access: str, default: Any = None, *, pdo: bool = False,
            lo: Optional[int] = None, hi: Optional[int] = None, desc: str = "", sub: Optional[int] = None) -> None:
        d = {"ParameterName": name, "ObjectType": f"0x{VAR:X}", "DataType": f"0x{dtype:04X}", "AccessType": access}
        if default is not None:
            d["DefaultValue"] = default if isinstance(default, str) else (f"0x{default:X}" if default >= 0 else str(default))
        d["PDOMapping"] = "1" if pdo else "0"
        if lo is not None:
            d["LowLimit"] = f"0x{lo:X}" if lo >= 0 else str(lo)
        if hi is not None:
            d["HighLimit"] = f"0x{hi:X}" if hi >= 0 else str(hi)
        if desc:
            d["Description"] = desc
        key = f"{index:04X}" if sub is None else f"{index:04X}sub{sub:X}"
        self.objects.setdefault(index, []).append((key, d))

    def record(self, index: int, name: str, kind: int, subs: list[tuple[str, int, str, Any, bool]], desc: str = "") -> None:
        """subs: (name, data type, access, default, mappable) for sub 1..n; sub 0 = highest sub."""
        head = {"ParameterName": name, "ObjectType": f"0x{kind:X}", "SubNumber": f"0x{len(subs) + 1:X}"}
        if desc:
            head["Description"] = desc
        self.objects.setdefault(index, []).append((f"{index:04X}", head))
        self.var(index, "Highest sub-index supported", UNSIGNED8, "ro", len(subs), sub=0)
        for k, (n, t, a, dflt, pdo) in enumerate(subs, start=1):
            self.var(index, n, t, a, dflt, pdo=pdo, sub=k)

    def render(self, file_name: str, description: str, device: dict[str, Any], comments: list[str]) -> str:
        out: list[str] = []

        def section(name: str, kv: dict[str, Any]) -> None:
            out.append(f"[{name}]")
            out.extend(f"{k}={v}" for k, v in kv.items())
            out.append("")

        section("FileInfo", {"FileName": file_name, "FileVersion": 1, "FileRevision": 0, "EDSVersion": "4.0",
                             "Description": description, "CreationTime": "12:00PM", "CreationDate": "12-16-2026",
                             "CreatedBy": "python -m sim.bus.eds (from firmware/proto/cpgwalk.dbc)",
                             "ModificationTime": "12:00PM", "ModificationDate": "12-16-2026",
                             "ModifiedBy": "python -m sim.bus.eds"})
        section("DeviceInfo", device)
        section("DummyUsage", {f"Dummy000{k}": 0 for k in range(1, 8)})
        section("Comments", {"Lines": len(comments), **{f"Line{k}": c for k, c in enumerate(comments, start=1)}})
        groups = {"MandatoryObjects": [i for i in sorted(self.objects) if i in (0x1000, 0x1001, 0x1018)],
                  "OptionalObjects": [i for i in sorted(self.objects) if i not in (0x1000, 0x1001, 0x1018) and (i < 0x2000 or i >= 0x6000)],
                  "ManufacturerObjects": [i for i in sorted(self.objects) if 0x2000 <= i < 0x6000]}
        for g, idx in groups.items():
            section(g, {"SupportedObjects": len(idx), **{str(k): f"0x{i:04X}" for k, i in enumerate(idx, start=1)}})
            for i in idx:
                for key, d in self.objects[i]:
                    section(key, d)
        return "\n".join(out)


def _pdo_objects(e: _Eds, pdos: tuple[Pdo, ...], spare: int = 0) -> None:
    """PDO communication and mapping objects (+ `spare` disabled, empty PDOs of each kind) and the
    manufacturer objects the PDOs map."""
    for kind in ("rpdo", "tpdo"):
        mine = [p for p in pdos if p.kind == kind]
        comm0, map0 = (0x1400, 0x1600) if kind == "rpdo" else (0x1800, 0x1A00)
        cobs = (0x200, 0x300, 0x400, 0x500) if kind == "rpdo" else (0x180, 0x280, 0x380, 0x480)
        what = "RPDO" if kind == "rpdo" else "TPDO"
        for n in range(1, len(mine) + spare + 1):
            p = mine[n - 1] if n <= len(mine) else None
            cob = p.cob if p is not None else cobs[n - 1]
            cob_default = f"$NODEID+0x{cob:X}" if p is not None else f"$NODEID+0x{0x80000000 | cob:X}"
            e.record(comm0 + n - 1, f"{what}{n} communication parameter", RECORD, [
                ("COB-ID", UNSIGNED32, "rw", cob_default, False),
                ("Transmission type", UNSIGNED8, "rw", 1, False)],
                desc=(f"{p.message} of the DBC; transmission type 1: synchronous, every SYNC" if p is not None
                      else "spare: disabled (bit 31); a master may map standard objects here"))
            entries = p.entries if p is not None else ()
            subs = [(f"Mapping entry {k}", UNSIGNED32, "rw", (en.index << 16) | en.bits, False)
                    for k, en in enumerate(entries, start=1)]
            subs += [(f"Mapping entry {k}", UNSIGNED32, "rw", 0, False) for k in range(len(entries) + 1, 9)]
            e.objects.setdefault(map0 + n - 1, []).append((f"{map0 + n - 1:04X}", {
                "ParameterName": f"{what}{n} mapping parameter", "ObjectType": f"0x{RECORD:X}", "SubNumber": "0x9"}))
            e.var(map0 + n - 1, "Number of mapped objects", UNSIGNED8, "rw", len(entries), lo=0, hi=8, sub=0)
            for k, (name, t, a, dflt, _) in enumerate(subs, start=1):
                e.var(map0 + n - 1, name, t, a, dflt, sub=k)
            for en in entries:
                e.var(en.index, "_".join(en.names),
                      en.data_type, "rww" if kind == "rpdo" else "ro", 0, pdo=True,
                      lo=en.lo if en.bits < 32 or en.signed else None, hi=en.hi if en.bits < 32 or en.signed else None,
                      desc=f"{what}{n} ({p.message}): {en.text}")


def _comm_objects(e: _Eds, device_type: int, product: int, name: str, hb_ms: int) -> None:
    e.var(0x1000, "Device type", UNSIGNED32, "ro", device_type)
    e.var(0x1001, "Error register", UNSIGNED8, "ro", 0, pdo=True)
    e.var(0x1005, "COB-ID SYNC", UNSIGNED32, "rw", 0x80)
    e.var(0x1008, "Manufacturer device name", VISIBLE_STRING, "const", name)
    e.var(0x1017, "Producer heartbeat time", UNSIGNED16, "rw", hb_ms, desc="ms; the DBC's HB_* GenMsgCycleTime")
    e.record(0x1018, "Identity object", RECORD, [
        ("Vendor-ID", UNSIGNED32, "ro", VENDOR_ID, False), ("Product code", UNSIGNED32, "ro", product, False),
        ("Revision number", UNSIGNED32, "ro", REVISION, False), ("Serial number", UNSIGNED32, "ro", 0, False)])
    e.var(0x1019, "Synchronous counter overflow value", UNSIGNED8, "rw", SYNC_OVERFLOW,
          desc="SYNC carries a counter 1..240; SYNC without the counter byte is accepted too")


def _device_info(product: str, code: int, n_rx: int, n_tx: int, master: bool) -> dict[str, Any]:
    d: dict[str, Any] = {"VendorName": "cpgwalk", "VendorNumber": f"0x{VENDOR_ID:08X}", "ProductName": product,
                         "ProductNumber": f"0x{code:08X}", "RevisionNumber": f"0x{REVISION:08X}", "OrderCode": product}
    for rate in (10, 20, 50, 125, 250, 500, 800, 1000):
        d[f"BaudRate_{rate}"] = 1 if rate == 1000 else 0
    d.update({"SimpleBootUpMaster": 1 if master else 0, "SimpleBootUpSlave": 0 if master else 1, "Granularity": 8,
              "DynamicChannelsSupported": 0, "GroupMessaging": 0, "NrOfRXPDO": n_rx, "NrOfTXPDO": n_tx,
              "LSS_Supported": 0, "CompactPDO": 0})
    return d


def hb_ms(db: Any) -> int:
    ct = db.get_message_by_name("HB_CTRL").cycle_time
    return int(ct or 1000)


def drive_eds(db: Any) -> str:
    e = _Eds()
    pdos = drive_pdos(db)
    _comm_objects(e, DRIVE_DEVICE_TYPE, PRODUCT_DRIVE, "cpgwalk simulated CiA 402 drive", hb_ms(db))
    e.record(0x1200, "SDO server parameter", RECORD, [
        ("COB-ID client to server", UNSIGNED32, "ro", "$NODEID+0x600", False),
        ("COB-ID server to client", UNSIGNED32, "ro", "$NODEID+0x580", False)])
    _pdo_objects(e, pdos, spare=1)
    # CiA 402: units of the simulated drive: position 1e-4 rad, velocity 1e-3 rad/s (the DBC's)
    e.var(0x603F, "Error code", UNSIGNED16, "ro", 0, pdo=True, desc="the last EMCY error code (0: none)")
    e.var(0x6040, "Controlword", UNSIGNED16, "rww", 0, pdo=True)
    e.var(0x6041, "Statusword", UNSIGNED16, "ro", 0, pdo=True)
    e.var(0x605A, "Quick stop option code", INTEGER16, "rw", 2, lo=0, hi=7,
          desc="2: stop on the quick stop ramp, then switch on disabled (the simulated drive stops at once)")
    e.var(0x6060, "Modes of operation", INTEGER8, "rww", 0, pdo=True,
          desc="8: cyclic synchronous position (the only mode supported; others are refused with abort 0x06090030)")
    e.var(0x6061, "Modes of operation display", INTEGER8, "ro", 0, pdo=True)
    e.var(0x6064, "Position actual value", INTEGER32, "ro", 0, pdo=True, desc="position units: 1e-4 rad")
    e.var(0x606C, "Velocity actual value", INTEGER32, "ro", 0, pdo=True, desc="velocity units: 1e-3 rad/s")
    e.var(0x6077, "Torque actual value", INTEGER16, "ro", 0, pdo=True, desc="1e-3 N.m (not per mille: the simulated joint has no rated torque)")
    e.var(0x607A, "Target position", INTEGER32, "rww", 0, pdo=True, desc="position units: 1e-4 rad")
    e.objects.setdefault(0x607D, []).append(("607D", {"ParameterName": "Software position limit",
                                                    "ObjectType": f"0x{ARRAY:X}", "SubNumber": "0x3"}))
    e.var(0x607D, "Number of entries", UNSIGNED8, "ro", 2, sub=0)
    e.var(0x607D, "Min position limit", INTEGER32, "ro", 0, sub=1, desc="the joint's limit, 1e-4 rad (set per joint)")
    e.var(0x607D, "Max position limit", INTEGER32, "ro", 0, sub=2, desc="the joint's limit, 1e-4 rad (set per joint)")
    e.var(0x6502, "Supported drive modes", UNSIGNED32, "ro", CSP_SUPPORTED, desc="bit 7: cyclic synchronous position")
    comments = ["The cpgwalk servo drive (sim/bus): CiA 402, cyclic synchronous position only.",
                "Generated from firmware/proto/cpgwalk.dbc by python -m sim.bus.eds; do not edit by hand.",
                "RPDO1/TPDO1 carry the DBC's compact SERVO_CMD/SERVO_STATE (manufacturer objects 0x2001.., 0x2101..).",
                "Units: position 1e-4 rad, velocity 1e-3 rad/s, effort 1e-3 N.m."]
    return e.render(DRIVE_EDS.name, "cpgwalk simulated CiA 402 servo drive (CSP)",
                    _device_info("cpgwalk drive", PRODUCT_DRIVE, 2, 2, False), comments)


def ctrl_eds(db: Any) -> str:
    e = _Eds()
    pdos = ctrl_pdos(db)
    _comm_objects(e, 0, PRODUCT_CTRL, "cpgwalk controller", hb_ms(db))
    e.objects.setdefault(0x1016, []).append(("1016", {"ParameterName": "Consumer heartbeat time",
                                                    "ObjectType": f"0x{ARRAY:X}", "SubNumber": "0x17"}))
    e.var(0x1016, "Number of entries", UNSIGNED8, "ro", 22, sub=0)
    for n in range(1, 23):
        e.var(0x1016, f"Consumer heartbeat time {n}", UNSIGNED32, "ro", (n << 16) | (hb_ms(db) * 3 // 2), sub=n,
              desc=f"node {n} (bits 16..23), time in ms (bits 0..15): 1.5 heartbeat periods")
    _pdo_objects(e, pdos)
    comments = ["The cpgwalk controller (firmware/): the CANopen master, SYNC producer in real time.",
                "Generated from firmware/proto/cpgwalk.dbc by python -m sim.bus.eds; do not edit by hand.",
                "It has no SDO server: its objects are documentation of its PDOs for CANopen tools.",
                "RPDO2 CTRL_TEACH is multiplexed by its first byte (bank b: joints 3b..3b+2)."]
    return e.render(CTRL_EDS.name, "cpgwalk CPG walking controller (CANopen master)",
                    _device_info("cpgwalk controller", PRODUCT_CTRL, 2, 3, True), comments)


def generate(dbc: pathlib.Path = DBC_PATH) -> dict[pathlib.Path, str]:
    db = cantools.database.load_file(str(dbc), strict=True)
    return {DRIVE_EDS: drive_eds(db), CTRL_EDS: ctrl_eds(db)}


def main(argv: Optional[list[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim.bus.eds", description=__doc__.split("\n\n")[0])
    ap.add_argument("--check", action="store_true", help="do not write: exit 1 if a committed EDS is not current")
    ap.add_argument("--dbc", type=pathlib.Path, default=DBC_PATH, help="the DBC (default: %(default)s)")
    args = ap.parse_args(argv)
    try:
        files = generate(args.dbc)
    except (OSError, ValueError) as exc:
        print(f"eds: error: {args.dbc}: {exc}".splitlines()[0], file=sys.stderr)
        return 2
    stale = 0
    for path, text in files.items():
        if args.check:
            have = path.read_text() if path.exists() else None
            if have != text:
                stale += 1
                print(f"eds: {path.relative_to(REPO_ROOT)} is not current with {args.dbc.name}: run python -m sim.bus.eds",
                      file=sys.stderr)
        else:
            tmp = path.with_suffix(".eds.tmp")
            tmp.write_text(text)
            tmp.replace(path)
            print(f"eds: wrote {path.relative_to(REPO_ROOT)}")
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
