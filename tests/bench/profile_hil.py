"""Where a lockstep tick's time goes: one HIL run (the firmware, the ODE robot, the UDP bus) under
cProfile with the process's CPU clock (a loaded machine inflates wall time, CPU time less), and the
firmware process's CPU from its rusage.

    unshare -rn sh -c 'ip link set lo up && python -m tests.bench.profile_hil --seconds 10'
    CPGWALK_BUS_FAST=0 ...   # the Python per-frame path, for comparison

Prints the run's figures, then the entries of the tick loop with the most CPU of their own
(tottime) and the lockstep tick's parts (cumulative). cProfile slows Python code more than C
code (about 2.5x here): read the shares, not the absolute times.
"""
from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import resource
import sys
import tempfile
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.bench.profile_hil", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="play", choices=("stand", "play"))
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--top", type=int, default=15)
    ap.add_argument("--port", type=int, default=47000 + os.getpid() % 1000)
    args = ap.parse_args(argv)
    from hil.run import RunConfig, run_hil
    from sim.bus import fastpath
    from sim.base.paths import REPO_ROOT
    with tempfile.TemporaryDirectory(prefix="profile_hil_") as tmp:
        cfg = RunConfig(scenario=args.scenario, seconds=args.seconds, bus="udp", port=args.port, out=Path(tmp),
                        teacher=REPO_ROOT / "sim/examples/example_walk6.csv" if args.scenario == "play" else None,
                        pictures=False, progress=False, retry_s=3.0, peer_timeout_s=10.0,
                        fw_args=("--sdo-timeout-ms", "5000", "--bootup-timeout-ms", "20000"))
        pr = cProfile.Profile(time.process_time)
        ch0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        pr.enable()
        res = run_hil(cfg)
        pr.disable()
        ch1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if not res.ok:
        print(f"profile_hil: the run failed: {res.error}", file=sys.stderr)
        return 1
    s = res.summary
    fw = ch1.ru_utime + ch1.ru_stime - ch0.ru_utime - ch0.ru_stime
    why = fastpath.unavailable()
    print(f"profile_hil: {s['ticks']} ticks, {s['ticks_per_wall_s']:.0f} ticks/s under the profiler, simulator "
          f"process {s['cpu_us_per_tick']:.0f} us CPU per tick (profiled), firmware {fw / s['ticks'] * 1e6:.0f} us "
          f"CPU per tick (boot included); per-frame path: "
          f"{'Python' if os.environ.get('CPGWALK_BUS_FAST') == '0' or why else 'C'}; load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    st = pstats.Stats(pr, stream=sys.stdout)
    st.sort_stats("tottime").print_stats(args.top)
    st.print_callees(r"lockstep.py:\d+\(tick\)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
