"""The firmware over a real SocketCAN interface, lockstep against the Python peer:
`python -m tests.fwbus.socketcan_check [--channel vcan0]` (exit 0 when every check holds).

A plain module rather than a pytest file so that it starts quickly inside the QEMU guest
(tests/fwbus/test_host_socketcan.py runs it there, or natively where the kernel has CAN).
"""
from __future__ import annotations

import argparse
import sys

import can

from tests.fwbus.build_util import build_firmware
from tests.fwbus.fwproc import firmware
from tests.fwbus.peer import Peer, sine_teacher

TEACHER = sine_teacher({"rlj3": (3000, 2000), "rlj4": (-6000, 3000), "rlj5": (2000, 1500),
                        "llj3": (3000, -2000), "llj4": (-6000, -3000), "llj5": (2000, -1500)}, 13.0)
PITCH_NODES = {"rlj3": 13, "rlj4": 14, "rlj5": 15, "llj3": 19, "llj4": 20, "llj5": 21}


def check(iface: str = "vcan0", n: int = 100) -> None:
    """Raises AssertionError (with what differs) unless the lockstep run and the peer loss behave."""
    build_firmware()
    bus = can.Bus(interface="socketcan", channel=iface, receive_own_messages=False)
    try:
        with firmware("--bus", "socketcan", "--channel", iface, "--lockstep", "--ticks", str(n),
                      "--learn") as fw:
            peer = Peer(bus)
            peer.wait_boot(10.0)
            peer.run_lockstep(n, teacher=TEACHER, timeout=5.0)
            rc = fw.wait(10.0)
            summ = fw.summary()
            assert rc == 0, fw.stderr
        assert summ["ticks"] == n and summ["malformed"] == 0 and summ["lost"] == 0, summ
        for k, t in enumerate(peer.ticks, start=1):
            assert t.counter == k and t.target_counters == {k} and t.order[-1] == 0x1A0, k
            assert sorted(t.targets) == list(range(1, 23)), k
            for j, node in PITCH_NODES.items():
                assert t.targets[node] == TEACHER(k)[j], (k, j)
        # the peer dies: the firmware reports and exits, never hangs
        with firmware("--bus", "socketcan", "--channel", iface, "--lockstep", "--peer-timeout-ms", "500") as fw:
            peer = Peer(bus)
            peer.wait_boot(10.0)
            peer.run_lockstep(10, timeout=5.0)
            rc = fw.wait(10.0)
            assert rc == 3 and "peer lost" in fw.stderr, fw.stderr
    finally:
        bus.shutdown()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.fwbus.socketcan_check", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--channel", default="vcan0")
    ap.add_argument("--ticks", type=int, default=100)
    args = ap.parse_args(argv)
    try:
        check(args.channel, args.ticks)
    except AssertionError as exc:
        print(f"socketcan_check: FAILED on {args.channel}: {exc}", file=sys.stderr)
        return 1
    except (OSError, can.CanError) as exc:
        print(f"socketcan_check: {args.channel}: {exc}", file=sys.stderr)
        return 1
    print(f"socketcan_check: OK on {args.channel} ({args.ticks} lockstep ticks, peer loss detected)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
