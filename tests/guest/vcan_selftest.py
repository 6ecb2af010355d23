"""Sends given frames over a SocketCAN interface and prints what a second socket received (JSON).

Run where the interface exists (in the guest: `python -m tests.guest.vcan_selftest --frames JSON`).
Two directions, each through the kernel between two different sockets:
  python-can (interface 'socketcan') -> raw AF_CAN socket (Python's socket module), and
  raw AF_CAN socket -> python-can.
The caller compares the output with the frames it asked for; nothing is checked here.
"""
from __future__ import annotations

import argparse
import json
import socket
import struct
import sys

# struct can_frame (linux/can.h): u32 can_id (flags in the top bits), u8 len, 3 pad bytes, 8 data
CAN_FRAME = struct.Struct("=IB3x8s")
CAN_EFF_FLAG = 0x80000000
CAN_EFF_MASK = 0x1FFFFFFF
CAN_SFF_MASK = 0x7FF


def _raw_socket(iface: str, timeout: float) -> socket.socket:
    s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    s.bind((iface,))
    s.settimeout(timeout)
    return s


def _raw_encode(can_id: int, extended: bool, data: bytes) -> bytes:
    cid = (can_id & CAN_EFF_MASK) | CAN_EFF_FLAG if extended else can_id & CAN_SFF_MASK
    return CAN_FRAME.pack(cid, len(data), data.ljust(8, b"\0"))


def _raw_decode(buf: bytes) -> list:
    cid, length, data = CAN_FRAME.unpack(buf[:CAN_FRAME.size])
    extended = bool(cid & CAN_EFF_FLAG)
    return [cid & (CAN_EFF_MASK if extended else CAN_SFF_MASK), extended, data[:length].hex()]


def run(iface: str, frames: list, timeout: float) -> dict:
    import can  # imported here so --help works without python-can

    out: dict = {"iface": iface}
    # python-can -> raw
    rx = _raw_socket(iface, timeout)
    with can.Bus(interface="socketcan", channel=iface) as bus:
        for can_id, extended, hexdata in frames:
            bus.send(can.Message(arbitration_id=can_id, is_extended_id=extended,
                                 data=bytes.fromhex(hexdata)))
        got = []
        try:
            for _ in frames:
                got.append(_raw_decode(rx.recv(CAN_FRAME.size)))
        except TimeoutError:
            pass
        out["python_can_to_raw"] = got
    rx.close()
    # raw -> python-can
    with can.Bus(interface="socketcan", channel=iface) as bus:
        tx = _raw_socket(iface, timeout)
        for can_id, extended, hexdata in frames:
            tx.send(_raw_encode(can_id, extended, bytes.fromhex(hexdata)))
        tx.close()
        got = []
        for _ in frames:
            msg = bus.recv(timeout)
            if msg is None:
                break
            got.append([msg.arbitration_id, msg.is_extended_id, bytes(msg.data).hex()])
        out["raw_to_python_can"] = got
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.guest.vcan_selftest", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--iface", default="vcan0")
    ap.add_argument("--frames", required=True,
                    help='JSON list of [id, extended, "hexdata"], e.g. [[291, false, "0102"]]')
    ap.add_argument("--timeout", type=float, default=5.0, help="per-frame receive timeout, s")
    args = ap.parse_args(argv)
    try:
        frames = json.loads(args.frames)
        if not isinstance(frames, list):
            raise ValueError("not a list")
    except ValueError as e:
        print(f"vcan_selftest: --frames: bad JSON ({e})", file=sys.stderr)
        return 2
    try:
        result = run(args.iface, frames, args.timeout)
    except OSError as e:
        print(f"vcan_selftest: {args.iface}: {e}", file=sys.stderr)
        return 1
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
