"""Bus benchmarks: the protocol's bus load (from the DBC), and the firmware process's tick round
trip and lockstep throughput against a Python peer over the host-local UDP bus and over vcan0
(natively when the kernel has CAN, else in the QEMU guest of tests/guest, under software
emulation: those figures measure the emulator as much as the code).

Set CPGWALK_BENCH_GUEST=0 to skip the guest run (it takes a minute or two).
"""
from __future__ import annotations

import json
import os
import sys

from sim.bus import busload
from tests.bench.common import report
from tests.fwbus import rtt
from tests.fwbus.build_util import ROOT


def realtime_lateness(ticks: int) -> dict[str, int]:
    """cpgwalk-fw in real time (20 ms, SYNC producer) on the UDP bus for `ticks` ticks: the worst
    lateness of a tick after its absolute deadline, and the deadlines missed, from its summary."""
    from tests.fwbus.build_util import build_firmware
    from tests.fwbus.fwproc import firmware, fresh_port

    build_firmware()
    with firmware("--bus", "udp", "--port", str(fresh_port()), "--ticks", str(ticks), "--learn") as fw:
        rc = fw.wait(ticks * 0.02 + 30)
        if rc != 0:
            raise RuntimeError(f"cpgwalk-fw exited with {rc}: {fw.stderr[-300:]}")
        return fw.summary()


def main() -> int:
    report("bus_load_pct", round(busload.bus_load_pct(20.0, teach_banks=8), 2), "%")
    report("bus_load_pct_6_learning_joints", round(busload.bus_load_pct(20.0, teach_banks=2), 2), "%")
    report("bus_load_pct_100hz", round(busload.bus_load_pct(10.0, teach_banks=8), 2), "%")
    rt = realtime_lateness(250)
    report("fw_rt_max_late_us", rt["max_late_us"], "us")
    report("fw_rt_overruns", rt["overruns"], "ticks")
    r = rtt.measure("udp", ticks=1000)
    report("hil_rtt_p50_udp_us", round(r["p50_us"], 1), "us")
    report("hil_rtt_p99_udp_us", round(r["p99_us"], 1), "us")
    report("hil_lockstep_ticks_per_s", round(r["ticks_per_s"], 1), "ticks/s")
    if os.environ.get("CPGWALK_BENCH_GUEST", "1") == "0":
        print("bench: vcan round trip skipped (CPGWALK_BENCH_GUEST=0)", file=sys.stderr)
        return 0
    from tests.guest import GuestError, run_on_vcan, venv_env

    try:
        g = run_on_vcan([str(ROOT / ".venv" / "bin" / "python"), "-m", "tests.fwbus.rtt", "--bus", "socketcan",
                         "--ticks", "300", "--json"], timeout=400, cwd=ROOT, env=venv_env())
    except GuestError as exc:
        print(f"bench: vcan round trip not measured: {exc}", file=sys.stderr)
        return 1
    if g.returncode != 0:
        print(f"bench: vcan round trip failed: {g.stderr.strip()[-300:]}", file=sys.stderr)
        return 1
    v = json.loads(g.stdout.strip().splitlines()[-1])
    where = "guest (TCG emulation)" if getattr(g, "in_guest", False) else "native"
    report("hil_rtt_p50_vcan_us", round(v["p50_us"], 1), "us")
    report("hil_rtt_p99_vcan_us", round(v["p99_us"], 1), "us")
    report("hil_lockstep_ticks_per_s_vcan", round(v["ticks_per_s"], 1), "ticks/s")
    print(f"bench: the vcan figures above were measured {where}", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
