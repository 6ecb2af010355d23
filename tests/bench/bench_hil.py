"""HIL benchmarks: the whole loop (cpgwalk-fw --lockstep, the ODE robot, the 25 simulated CANopen
nodes encoding/decoding through cantools) playing the example gait.

bench_bus.py already reports hil_rtt_p50/p99_udp_us, hil_rtt_p50/p99_vcan_us and
hil_lockstep_ticks_per_s for the firmware against a minimal Python peer (no physics); the figures
here carry the simulator too, under their own names:

  hil_sim_rtt_p50_udp_us, hil_sim_rtt_p99_udp_us   SYNC sent -> CTRL_STATUS received, wall, UDP bus
  hil_sim_ticks_per_s_udp                          lockstep ticks per wall second (physics included)
  hil_sim_realtime_factor_udp                      simulated seconds per wall second
  hil_sim_cpu_us_per_tick_udp                      the simulator process's CPU per tick (a loaded machine
                                                   inflates wall figures, this one less), anchored to
  hil_sim_cpu_us_per_tick_udp_python               the same run on the Python per-frame path (CPGWALK_BUS_FAST=0)
  hil_firmware_cpu_us_per_tick_udp                 the firmware process's CPU per tick (its CANopen boot included)
The anchors: issue 15's 521 ticks/s (10.4x real time) before the C per-frame path (sim/bus/fastpath.py).
  hil_peer_kill_detect_ms                          firmware SIGKILLed mid-run -> the HIL's error line
  hil_peer_freeze_detect_ms                        firmware SIGSTOPped (alive, silent) -> the error line
  hil_sim_rtt_p50_vcan_us, hil_sim_rtt_p99_vcan_us over vcan0 (natively, or in the QEMU guest under
                                                   software emulation: that measures the emulator)
Set CPGWALK_BENCH_GUEST=0 to skip the vcan run.
"""
from __future__ import annotations

import json
import os
import signal
import sys
import tempfile
from pathlib import Path

from tests.bench.common import report

WALK_REL = "sim/examples/example_walk6.csv"


def main() -> int:
    from hil.firmware import FW_BIN
    from hil.run import RunConfig, run_hil
    from sim.base.paths import REPO_ROOT
    if not FW_BIN.exists():
        print(f"bench_hil: {FW_BIN} not built", file=sys.stderr)
        return 1
    walk = REPO_ROOT / WALK_REL
    port = 57000 + os.getpid() % 1000
    with tempfile.TemporaryDirectory(prefix="bench_hil_") as tmp:
        t = Path(tmp)
        runs = {}
        for path, fast in (("python", "0"), ("c", "1")):   # the same run on both per-frame paths
            old = os.environ.get("CPGWALK_BUS_FAST")
            os.environ["CPGWALK_BUS_FAST"] = fast
            try:
                # the CANopen master's timeouts made generous: a loaded machine must not end the boot
                res = run_hil(RunConfig(scenario="play", teacher=walk, seconds=10.0, bus="udp", port=port,
                                        out=t / f"play_{path}", pictures=False, progress=False,
                                        fw_args=("--sdo-timeout-ms", "5000", "--bootup-timeout-ms", "20000")))
            finally:
                if old is None:
                    os.environ.pop("CPGWALK_BUS_FAST", None)
                else:
                    os.environ["CPGWALK_BUS_FAST"] = old
            if not res.ok:
                print(f"bench_hil: play run ({path} path) failed: {res.error}", file=sys.stderr)
                return 1
            runs[path] = res.summary
        s, py = runs["c"], runs["python"]
        report("hil_sim_rtt_p50_udp_us", round(s["rtt_p50_us"], 1), "us", f"{py['rtt_p50_us']:.1f} us python path")
        report("hil_sim_rtt_p99_udp_us", round(s["rtt_p99_us"], 1), "us", f"{py['rtt_p99_us']:.1f} us python path")
        report("hil_sim_ticks_per_s_udp", round(s["ticks_per_wall_s"], 1), "ticks/s",
               f"521 ticks/s issue 15; {py['ticks_per_wall_s']:.1f} ticks/s python path now")
        report("hil_sim_realtime_factor_udp", round(s["ticks_per_wall_s"] * 0.02, 2), "x",
               f"10.4 x issue 15; {py['ticks_per_wall_s'] * 0.02:.2f} x python path now")
        report("hil_sim_cpu_us_per_tick_udp", s["cpu_us_per_tick"], "us", f"{py['cpu_us_per_tick']} us python path")
        report("hil_sim_cpu_us_per_tick_udp_python", py["cpu_us_per_tick"], "us")
        report("hil_firmware_cpu_us_per_tick_udp", round(s["firmware_cpu_s"] / s["ticks"] * 1e6, 1), "us",
               f"{py['firmware_cpu_s'] / py['ticks'] * 1e6:.1f} us python path")
        print(f"bench_hil: load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores", file=sys.stderr, flush=True)
        for name, sig in (("hil_peer_kill_detect_ms", signal.SIGKILL), ("hil_peer_freeze_detect_ms", signal.SIGSTOP)):
            r = run_hil(RunConfig(scenario="stand", seconds=10.0, bus="udp", port=port + 1, out=t / name,
                                  pictures=False, progress=False, kill_firmware_at=50, kill_signal=int(sig)))
            if r.ok or r.summary.get("fault_detect_ms") is None:
                print(f"bench_hil: {name}: the fault was not detected ({r.error})", file=sys.stderr)
                return 1
            report(name, round(r.summary["fault_detect_ms"], 1), "ms")
        if os.environ.get("CPGWALK_BENCH_GUEST", "1") == "0":
            print("bench_hil: vcan run skipped (CPGWALK_BENCH_GUEST=0)", file=sys.stderr)
            return 0
        from tests.guest import GuestError, run_on_vcan, venv_env
        out = t / "vcan"
        try:
            g = run_on_vcan(["python", "-m", "hil", "run", "--bus", "vcan0", "--scenario", "play", "--teacher",
                             str(walk), "--seconds", "2", "--out", str(out), "--no-pictures",
                             "--connect-timeout", "60"], timeout=400, cwd=REPO_ROOT, env=venv_env(), rw_dirs=[t])
        except GuestError as exc:
            print(f"bench_hil: vcan run not measured: {exc}", file=sys.stderr)
            return 1
        if g.returncode != 0:
            print(f"bench_hil: vcan run failed: {g.stderr.strip()[-300:]}", file=sys.stderr)
            return 1
        v = json.loads((out / "summary.json").read_text())
        report("hil_sim_rtt_p50_vcan_us", round(v["rtt_p50_us"], 1), "us")
        report("hil_sim_rtt_p99_vcan_us", round(v["rtt_p99_us"], 1), "us")
        where = "in the QEMU guest (TCG emulation)" if getattr(g, "in_guest", False) else "natively"
        print(f"bench_hil: the vcan figures were measured {where}", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
