"""Tick round trip and lockstep throughput of the firmware process against a Python peer:
`python -m tests.fwbus.rtt [--bus udp|socketcan] [--ticks N]`.

The peer (tests/fwbus/peer.py) plays the simulator side in lockstep without physics: it sends the 22
servo states, then SYNC(k), and waits for the controller's CTRL_STATUS(k). The round trip is SYNC
sent -> CTRL_STATUS received (the controller's decode, CPG tick and 25 frames out, plus the
transport both ways and python-can's receive path); the throughput is ticks per wall second of
the whole loop, so it is bounded by the Python peer, not by the firmware.
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import can

from tests.fwbus.build_util import build_firmware
from tests.fwbus.fwproc import firmware, fresh_port
from tests.fwbus.loopback import DEFAULT_GROUP, udp_bus
from tests.fwbus.peer import ID_SYNC, Peer, msg, next_counter, sine_teacher, teach_frames

TEACHER = sine_teacher({"rlj3": (3000, 2000), "rlj4": (-6000, 3000), "rlj5": (2000, 1500),
                        "llj3": (3000, -2000), "llj4": (-6000, -3000), "llj5": (2000, -1500)}, 13.0)


def percentile(xs: list[float], q: float) -> float:
    s = sorted(xs)
    i = min(len(s) - 1, max(0, round(q / 100 * (len(s) - 1))))
    return s[i]


def measure(bus_kind: str = "udp", ticks: int = 500, iface: str = "vcan0") -> dict[str, float]:
    build_firmware()
    if bus_kind == "udp":
        port = fresh_port()
        bus = udp_bus(port=port)
        args = ["--bus", "udp", "--channel", DEFAULT_GROUP, "--port", str(port)]
    else:
        port = 0
        bus = can.Bus(interface="socketcan", channel=iface, receive_own_messages=False)
        args = ["--bus", "socketcan", "--channel", iface]
    rtts: list[float] = []
    try:
        with firmware(*args, "--lockstep", "--ticks", str(ticks), "--learn") as fw:
            peer = Peer(bus, port=port)
            peer.wait_boot(10.0)
            counter = 0
            t0 = time.perf_counter()
            for k in range(1, ticks + 1):
                peer.send_states(counter)
                for m in teach_frames(counter, TEACHER(k)):
                    peer.send(m)
                counter = next_counter(counter)
                t_sync = time.perf_counter()
                peer.send(msg(ID_SYNC, bytes([counter])))
                tick = peer.collect(counter, timeout=5.0, retry=0)
                rtts.append((time.perf_counter() - t_sync) * 1e6)
                for node, v in tick.targets.items():
                    peer.target[node - 1] = v
                peer.step()
                peer.log.clear()  # keep memory flat on long runs
            wall = time.perf_counter() - t0
            rc = fw.wait(10.0)
            if rc != 0:
                raise RuntimeError(f"firmware exited with {rc}: {fw.stderr[-500:]}")
    finally:
        bus.shutdown()
    return {"p50_us": percentile(rtts, 50), "p99_us": percentile(rtts, 99), "ticks_per_s": ticks / wall,
            "ticks": float(ticks)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.fwbus.rtt", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bus", choices=["udp", "socketcan"], default="udp")
    ap.add_argument("--channel", default="vcan0", help="SocketCAN interface (default vcan0)")
    ap.add_argument("--ticks", type=int, default=500)
    ap.add_argument("--json", action="store_true", help="one JSON line instead of text")
    args = ap.parse_args(argv)
    if args.ticks < 10:
        print("rtt: --ticks must be at least 10", file=sys.stderr)
        return 2
    try:
        r = measure(args.bus, args.ticks, args.channel)
    except (OSError, RuntimeError, can.CanError) as exc:
        print(f"rtt: {args.bus}: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(r))
    else:
        print(f"{args.bus}: {int(r['ticks'])} lockstep ticks, round trip p50 {r['p50_us']:.0f} us, "
              f"p99 {r['p99_us']:.0f} us, {r['ticks_per_s']:.0f} ticks/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
