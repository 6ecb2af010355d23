"""Client sides of the real-server tests, run inside the launcher's private network namespace:

    python -m sim.simspark.server -- python -m tests.simspark.server_cases CASE --out result.json

Each case talks to the rcssserver3d the launcher started (127.0.0.1:3100, monitor :3200) and writes
what it measured as JSON; tests/simspark/test_server_real.py asserts on it. Cases:

- latency: a command sent in answer to the perception stamped T first shows at T + 0.04 (sync mode).
- standing: every joint held at 0 for 2 s; the torso height from the monitor (ground truth).
- clock: the server's clock after it ran unpaced (minutes of simulated time): printed time steps,
  the device's cycle count and lost-cycle count over 1000 cycles.
- monitor: raw monitor deltas while the robot moves, read by the fast path and the strict reader.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any


def latency() -> dict[str, Any]:
    from sim.simspark.device import SimSparkDevice
    dev = SimSparkDevice(mode="sync", beam=(-5.0, 0.0, 0.0))
    dev.start()
    c = dev.client
    rows = []
    try:
        # answer bare (syn) for a while (every joint keeps its last velocity, 0 after the settling)
        p = dev._last
        for _ in range(5):
            c.send("(syn)")
            p = c.recv()
        t_cmd = p.time
        c.send("(he1 1.000000)(syn)")          # in answer to the perception stamped t_cmd
        rows.append((p.time, math.degrees(p.joints["hj1"])))
        for _ in range(6):
            p = c.recv()
            rows.append((p.time, math.degrees(p.joints["hj1"])))
            c.send("(syn)")
    finally:
        dev.close()
    return {"t_cmd": t_cmd, "rows": rows, "mode": dev.mode}


def standing() -> dict[str, Any]:
    from sim.simspark.device import SimSparkDevice
    from sim.simspark.monitor import MonitorClient
    from sim.simspark.server_world import SimSparkWorld
    w = SimSparkWorld(SimSparkDevice(mode="sync"), monitor=MonitorClient())
    try:
        w.reset(settle_s=2.0)
        w.step(50)
        s = w.sensors()
        out = {"torso_pos": [float(v) for v in s.torso_pos], "truth": w.summary().get("truth"),
               "settle": w.settle_tilt}
    finally:
        w.close()
    return out


def clock(wait_s: float) -> dict[str, Any]:
    from sim.simspark.device import SimSparkDevice
    time.sleep(wait_s)                     # the server runs unpaced while no agent is connected
    dev = SimSparkDevice(mode="sync")
    try:
        f = dev.start()
        c0, t0, n0 = f.cycle, f.time, dev.client.stats.messages
        times = [f.time]
        for _ in range(1000):
            f = dev.step()
            times.append(f.time)
        steps = Counter(f"{b - a:.2f}" for a, b in zip(times, times[1:]))
        return {"t_first": t0, "t_last": f.time, "steps": dict(steps), "cycles": f.cycle - c0,
                "messages": dev.client.stats.messages - n0, "time_gaps": dev.time_gaps,
                "time_anomalies": dev.time_anomalies}
    finally:
        dev.close()


def monitor() -> dict[str, Any]:
    from sim.simspark.device import SimSparkDevice
    from sim.simspark.monitor import MonitorClient, index_full_scene, read_delta, read_delta_strict
    mon = MonitorClient()
    mon.connect()
    raw: list[bytes] = []
    take = mon._take

    def keep(payload: bytes) -> None:          # every payload, as the client sees it
        raw.append(payload)
        take(payload)
    mon._take = keep  # type: ignore[method-assign]
    dev = SimSparkDevice(mode="sync")
    try:
        dev.start()
        for k in range(150):
            a = 0.6 * math.sin(k * 0.15)
            dev.set_targets({"rlj3": a, "llj3": -a, "rlj4": -abs(a), "llj4": -abs(a), "raj1": a})
            dev.step()
            mon.poll()
        mon.drain()
    finally:
        dev.close()
        mon.close()
    idx = None
    agree = disagree = deltas = fulls = 0
    first_problem = None
    for p in raw:
        if b"(RSG 0 1)" in p:
            idx, _ = index_full_scene(p)
            fulls += 1
            continue
        if idx is None or not idx.chain:
            continue
        deltas += 1
        a, b = read_delta(p, idx), read_delta_strict(p, idx)
        if a == b:
            agree += 1
        else:
            disagree += 1
            first_problem = first_problem or repr((a, b))[:300]
        idx.local.update(a[0])
    return {"full": fulls, "deltas": deltas, "agree": agree, "disagree": disagree, "first_problem": first_problem,
            "torsos": idx.torsos if idx else None, "bytes_per_delta": sum(len(p) for p in raw if b"(RDS" in p) / max(1, deltas)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.simspark.server_cases", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("case", choices=("latency", "standing", "clock", "monitor"))
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--wait", type=float, default=6.0, help="clock: wall s to let the server run first")
    a = ap.parse_args(argv)
    res = {"latency": latency, "standing": standing, "monitor": monitor}.get(a.case, lambda: clock(a.wait))()
    a.out.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
