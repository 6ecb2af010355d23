"""Benchmarks of the SimSpark bridge.

    python -m tests.bench.bench_simspark            # decode costs, the fake server; the real server if installed

Always: the cost of one perception by the strict parser and by the fast path, the device's cycle
rate against the fake server. With an installed rcssserver3d (CPGWALK_RCSSSERVER3D or on PATH;
else it says why it skipped): it runs itself inside `python -m sim.simspark.server` (sync mode,
unpaced, a private network) twice:
- bridge: SimSparkWorld with the monitor (ground truth) driving a scripted gait, no bus;
- hil: `hil run --sim simspark --scenario play` with walk6 for 10 s (bus, firmware, bridge).
Each prints its wall real-time factor and the CPU time per cycle of every process (this Python
process, the server, the firmware), read from /proc: the machine is shared, so the wall figure
depends on the load, while `one_core_rtf` = 20 ms / (the CPU per cycle of all of them) is what one
core would give with nothing else on it (sync mode runs them one after the other).
"""
from __future__ import annotations

import math
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

from tests.bench.common import report

CLK = os.sysconf("SC_CLK_TCK")
REPO = Path(__file__).resolve().parents[2]


def _proc_cpu(pid: int) -> float:
    """CPU seconds (user + system) of a process, from /proc/PID/stat."""
    f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / CLK


def _self_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _children_named(name: str) -> list[int]:
    out = []
    for p in Path("/proc").iterdir():
        if not p.name.isdigit():
            continue
        try:
            stat = (p / "stat").read_text()
        except OSError:
            continue
        if f"({name})" in stat and int(stat.rsplit(")", 1)[1].split()[1]) == os.getpid():
            out.append(int(p.name))
    return out


def decode_costs() -> None:
    from sim.simspark.perception import decode, decode_fast
    from sim.simspark.sexp import parse
    from tests.simspark.recordings import recorded_messages
    rec = recorded_messages()
    for name, key in (("standing", "realtime:standing"), ("with_vision", "realtime:init")):
        msg = rec[key]
        for how, fn in (("strict", lambda m: decode(parse(m))), ("fast", decode_fast)):
            n = 2000
            t = time.process_time()       # CPU time: the machine is shared
            for _ in range(n):
                fn(msg)
            report(f"simspark_decode_{how}_{name}", (time.process_time() - t) / n * 1e6,
                   f"us CPU ({len(msg)} B message)")


def fake_server_rate() -> None:
    from sim.simspark.device import SimSparkDevice
    from tests.simspark.fake_server import FakeServer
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


def _figures(tag: str, cycles: int, wall: float, cpu: dict[str, float]) -> None:
    report(f"simspark_{tag}_rtf", cycles * 0.02 / wall, "x real time (wall, shared machine)")
    total = 0.0
    for who, c in cpu.items():
        report(f"simspark_{tag}_cpu_{who}", c / cycles * 1e6, "us CPU per cycle")
        total += c
    report(f"simspark_{tag}_one_core_rtf", 0.02 / (total / cycles), "x real time (20 ms / CPU per cycle, all processes)")


def inside_bridge(cycles: int = 1500) -> None:
    from sim.simspark.device import SimSparkDevice
    from sim.simspark.monitor import MonitorClient
    from sim.simspark.server_world import SimSparkWorld
    spid = int(os.environ["CPGWALK_SERVER_PID"])
    w = SimSparkWorld(SimSparkDevice(mode="sync"), monitor=MonitorClient())
    w.reset(settle_s=0.5)
    names = w.joint_names
    amp = {"rlj3": 0.25, "llj3": -0.25, "rlj4": -0.2, "llj4": -0.2, "rlj5": 0.1, "llj5": 0.1}
    import numpy as np
    base = np.zeros(len(names))
    idx = {j: names.index(j) for j in amp}
    c0, s0, t0 = _self_cpu(), _proc_cpu(spid), time.perf_counter()
    for k in range(cycles):
        tg = base.copy()
        ph = 2 * math.pi * 2.0 * k * 0.02
        for j, a in amp.items():
            tg[idx[j]] = a * math.sin(ph) if j[0] == "r" else -a * math.sin(ph)
        w.set_targets(tg)
        w.step(1)
        w.sensors()
    wall = time.perf_counter() - t0
    cpu = {"bridge": _self_cpu() - c0, "server": _proc_cpu(spid) - s0}
    w.close()
    _figures("bridge", cycles, wall, cpu)


def inside_hil(seconds: float = 10.0) -> None:
    from hil.run import RunConfig, run_hil
    spid = int(os.environ["CPGWALK_SERVER_PID"])
    marks: dict[str, float] = {}
    fw: list[int] = []

    def on_tick(a) -> None:  # noqa: ANN001
        if a.k == 1:
            fw.extend(_children_named("cpgwalk-fw"))
            marks.update(t=time.perf_counter(), c=_self_cpu(), s=_proc_cpu(spid), f=sum(_proc_cpu(p) for p in fw))
        if a.k == n:
            marks.update(t1=time.perf_counter(), c1=_self_cpu(), s1=_proc_cpu(spid), f1=sum(_proc_cpu(p) for p in fw))

    n = int(round(seconds / 0.02))
    import tempfile
    with tempfile.TemporaryDirectory() as out:
        res = run_hil(RunConfig(scenario="play", seconds=seconds, teacher=REPO / "teachers" / "walk6.csv",
                                out=Path(out), pictures=False, progress=False, sim="simspark", server_monitor_port=3200),
                      on_tick=on_tick)
    if not res.ok or "t1" not in marks:
        print(f"bench simspark_hil: failed: {res.error}", flush=True)
        return
    cycles = n - 1
    _figures("hil", cycles, marks["t1"] - marks["t"], {"bridge_and_bus": marks["c1"] - marks["c"],
                                                        "server": marks["s1"] - marks["s"],
                                                        "firmware": marks["f1"] - marks["f"]})


def real_server() -> None:
    from sim.simspark.server import ServerNotFound, find_install
    try:
        find_install()
    except ServerNotFound as e:
        print(f"bench simspark_server: skipped: {e}", flush=True)
        return
    fw = REPO / "build" / "firmware" / "host" / "cpgwalk-fw"
    for what in ("bridge", "hil"):
        if what == "hil" and not fw.exists():
            print(f"bench simspark_hil: skipped: firmware not built ({fw}; make firmware)", flush=True)
            continue
        r = subprocess.run([sys.executable, "-m", "sim.simspark.server", "--timeout", "900", "--", sys.executable,
                            "-m", "tests.bench.bench_simspark", "--inside", what], cwd=REPO, capture_output=True,
                           text=True, timeout=1000)
        sys.stdout.write(r.stdout)
        if r.returncode != 0:
            print(f"bench simspark_{what}: failed: {r.stderr.strip().splitlines()[-1] if r.stderr.strip() else r.returncode}")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--inside"]:
        {"bridge": inside_bridge, "hil": inside_hil}[argv[1]]()
        return 0
    decode_costs()
    fake_server_rate()
    real_server()
    return 0


if __name__ == "__main__":
    sys.exit(main())
