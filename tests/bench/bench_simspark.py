"""Benchmarks of the SimSpark bridge: decode cost per perception, cycle rate against the fake server."""
from __future__ import annotations

import time

from sim.simspark.device import SimSparkDevice
from sim.simspark.perception import decode_message
from tests.bench.common import report
from tests.simspark.fake_server import FakeServer
from tests.simspark.recordings import recorded_messages


def main() -> int:
    rec = recorded_messages()
    for name, key in (("standing", "realtime:standing"), ("with_vision", "realtime:init")):
        msg = rec[key]
        n = 2000
        t = time.perf_counter()
        for _ in range(n):
            decode_message(msg)
        report(f"simspark_decode_{name}", (time.perf_counter() - t) / n * 1e6, f"us ({len(msg)} B message)")
    with FakeServer(mode="sync") as fs:
        dev = SimSparkDevice(port=fs.port, mode="sync", settle_cycles=5)
        dev.start()
        n = 500
        t = time.perf_counter()
        for _ in range(n):
            dev.set_targets({"rlj3": 0.3})
            dev.step()
        dt = time.perf_counter() - t
        dev.close()
        out = dev.client.stats.bytes_out / max(1, len(fs.frames))
    report("simspark_sync_cycles_per_s", n / dt, "cycles/s (device + fake server in one process)")
    report("simspark_answer_bytes", out, "B per answer (22 velocities + syn)")
    return 0
