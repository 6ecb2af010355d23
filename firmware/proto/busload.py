"""Bus load of the cpgwalk CAN protocol, computed from the DBC: `python -m firmware.proto.busload`.

Each message's share comes from its DBC attributes: `CpgFramesPerSync` (frames sent once per
controller tick, i.e. per SYNC; CTRL_TEACH counts its 8 multiplexed banks) and `GenMsgCycleTime`
(the heartbeats, 1000 ms). Event frames (NMT, EMCY, CTRL_CMD) are sporadic and listed apart.

Frame length, classic CAN, 11-bit identifier, n data bytes (ISO 11898-1):
  unstuffed: 1 SOF + 11 id + 1 RTR + 1 IDE + 1 r0 + 4 DLC + 8n data + 15 CRC + 1 CRC delimiter
             + 1 ACK + 1 ACK delimiter + 7 EOF + 3 intermission = 47 + 8n bits;
  worst-case stuffing: the 34 + 8n bits from SOF to the end of the CRC may get one stuff bit per
  4 bits after the first, floor((34 + 8n - 1) / 4) extra bits: 8 bytes -> 111 + 24 = 135 bits.
"""
from __future__ import annotations

import argparse
import pathlib
import sys
from dataclasses import dataclass

import cantools

DBC_PATH = pathlib.Path(__file__).with_name("cpgwalk.dbc")
DEFAULT_TICK_MS = 20.0  # the simulator's step (SimSpark: 0.02 s)
BITRATE = 1_000_000


def frame_bits(n_bytes: int, stuffing: bool = True) -> int:
    """Bits on the wire of one classic standard-id data frame with n_bytes of data."""
    if not 0 <= n_bytes <= 8:
        raise ValueError(f"classic CAN carries 0..8 data bytes, not {n_bytes}")
    bits = 47 + 8 * n_bytes
    if stuffing:
        bits += (34 + 8 * n_bytes - 1) // 4
    return bits


@dataclass(frozen=True)
class Share:
    name: str
    frame_id: int
    length: int
    frames_per_s: float
    bits_per_s: float


def _attr(msg: cantools.database.Message, name: str) -> int:
    attrs = msg.dbc.attributes if msg.dbc is not None else {}
    return int(attrs[name].value) if name in attrs else 0


def shares(db: cantools.database.Database, tick_ms: float, teach_banks: int,
           stuffing: bool = True) -> tuple[list[Share], list[str]]:
    """Per-message bit rates at a tick of tick_ms; teach_banks of CTRL_TEACH's banks are sent per tick."""
    if tick_ms <= 0:
        raise ValueError(f"tick must be positive, got {tick_ms} ms")
    out: list[Share] = []
    sporadic: list[str] = []
    for msg in db.messages:
        per_sync = _attr(msg, "CpgFramesPerSync")
        if msg.name == "CTRL_TEACH":
            per_sync = min(per_sync, teach_banks)
        cycle_ms = _attr(msg, "GenMsgCycleTime")
        if per_sync > 0:
            rate = per_sync * 1000.0 / tick_ms
        elif cycle_ms > 0:
            rate = 1000.0 / cycle_ms
        else:
            sporadic.append(msg.name)
            continue
        out.append(Share(msg.name, msg.frame_id, msg.length, rate, rate * frame_bits(msg.length, stuffing)))
    return out, sporadic


def bus_load_pct(tick_ms: float = DEFAULT_TICK_MS, teach_banks: int = 8, stuffing: bool = True,
                 dbc: pathlib.Path = DBC_PATH, bitrate: int = BITRATE) -> float:
    """Bus load in percent of `bitrate` (worst case: all 8 teacher banks, worst-case stuffing)."""
    db = cantools.database.load_file(str(dbc), strict=True)
    rows, _ = shares(db, tick_ms, teach_banks, stuffing)
    return 100.0 * sum(r.bits_per_s for r in rows) / bitrate


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m firmware.proto.busload", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dbc", type=pathlib.Path, default=DBC_PATH)
    ap.add_argument("--tick-ms", type=float, default=DEFAULT_TICK_MS, help="controller tick (default 20)")
    ap.add_argument("--teach-banks", type=int, default=8,
                    help="CTRL_TEACH banks sent per tick (8 = all 22 joints learn; 2 = the 6 pitch joints)")
    ap.add_argument("--bitrate", type=int, default=BITRATE)
    ap.add_argument("--no-stuffing", action="store_true", help="count frames without stuff bits")
    ap.add_argument("-v", "--verbose", action="store_true", help="one line per message")
    args = ap.parse_args(argv)
    try:
        db = cantools.database.load_file(str(args.dbc), strict=True)
        rows, sporadic = shares(db, args.tick_ms, args.teach_banks, not args.no_stuffing)
    except (OSError, ValueError, cantools.database.UnsupportedDatabaseFormatError) as exc:
        print(f"busload: {args.dbc}: {exc}", file=sys.stderr)
        return 2
    total = sum(r.bits_per_s for r in rows)
    if args.verbose:
        for r in sorted(rows, key=lambda r: r.frame_id):
            print(f"  0x{r.frame_id:03X} {r.name:22s} {r.length} B {r.frames_per_s:8.1f}/s {r.bits_per_s / 1e3:8.2f} kbit/s")
    per_tick = total * args.tick_ms / 1000.0
    pct = 100.0 * total / args.bitrate
    print(f"tick {args.tick_ms:g} ms ({1000.0 / args.tick_ms:g} Hz), {args.teach_banks} teacher bank(s), "
          f"{'worst-case stuffing' if not args.no_stuffing else 'no stuffing'}: "
          f"{sum(r.frames_per_s for r in rows) * args.tick_ms / 1000.0:.1f} frames and {per_tick:.0f} bits per tick, "
          f"{total / 1e3:.1f} kbit/s = {pct:.1f} % of {args.bitrate / 1e6:g} Mbit/s")
    print(f"sporadic (not counted): {', '.join(sorted(sporadic))}" if args.verbose else
          f"sporadic frames not counted: {len(sporadic)} (NMT, EMCY, CTRL_CMD, SDO: the CANopen boot, firmware/canopen/README.md)")
    return 0 if pct <= 70.0 else 1


if __name__ == "__main__":
    sys.exit(main())
