"""The bus logs of the lockstep scenarios, as sha256 digests: the check that a change to the
per-frame path (sim/bus, the lockstep driver, the log writer, the firmware's host bus I/O) leaves
every frame on the wire as it was.

    python -m tests.hil.buslog_golden record --out digests.json   # before the change
    python -m tests.hil.buslog_golden check digests.json          # after: exit 1 on any difference
    python -m tests.hil.buslog_golden check tests/hil/buslog_golden.json   # the recorded ones

tests/hil/buslog_golden.json was recorded at d70c8c4 (after the C fast path of sim/bus/fastpath.py, the server agent
loop, the tree LCP solver and the retuned walk6; the C path's logs were first shown equal to those of
2618105, before it);
CPGWALK_BUS_FAST=0 runs the Python path, so both paths can be checked against it.

Run it in a private network namespace (`unshare -rn sh -c 'ip link set lo up && ...'`). The
scenarios: stand 5 s, play teachers/walk6.csv 10 s, learn it 60 s (stored), free 10 s from what was
stored, and the demo's learning run (hil.demo.learn: the test stand, the demo's teacher with its
posture columns, stopped after F = 0). SYNC retries would add frames, so the runs take generous
retry and peer timeouts (a loaded machine must not change the log); a run that retried anyway is
reported, not compared. The digests hold for one physics build and one firmware: a change of the
simulator's step (sim/csrc) or of the controller moves them, the per-frame path must not.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

ROBUST = {"retry_s": 3.0, "peer_timeout_s": 10.0}
# the firmware's CANopen master: SDO and boot-up timeouts a loaded machine cannot trip (no frames change)
FW_ROBUST = ("--sdo-timeout-ms", "5000", "--bootup-timeout-ms", "20000")


def _digest(path: Path) -> dict[str, Any]:
    data = path.read_bytes()
    return {"sha256": hashlib.sha256(data).hexdigest(), "lines": data.count(b"\n")}


def scenarios(tmp: Path, port: int) -> list[tuple[str, Callable[[], tuple[Path, dict[str, Any]]]]]:
    from hil.run import RunConfig, run_hil
    from sim.base.paths import REPO_ROOT
    walk6 = REPO_ROOT / "teachers" / "walk6.csv"
    nv = tmp / "nv"

    def hil(name: str, **kw: Any) -> Callable[[], tuple[Path, dict[str, Any]]]:
        def go() -> tuple[Path, dict[str, Any]]:
            res = run_hil(RunConfig(bus="udp", port=port, out=tmp / name, pictures=False, progress=False,
                                    fw_args=FW_ROBUST, **ROBUST, **kw))
            if not res.ok:
                raise RuntimeError(f"{name}: {res.error}")
            return tmp / name / "bus.log", res.summary
        return go

    def demo_learn() -> tuple[Path, dict[str, Any]]:
        import dataclasses
        from hil import demo_learn as stage
        from hil.demo_options import DemoOptions
        from hil.demo_teacher import _teacher, cpg_teacher, teacher_loop, teacher_reflex
        o = DemoOptions(out=tmp / "demo", bus="udp", port=port, progress=False,
                        peer_timeout_s=ROBUST["peer_timeout_s"])
        run_cfg = stage._run_cfg
        # the demo's runs take the default SYNC retry; here the generous one (the frames do not change)
        stage._run_cfg = lambda *a, **kw: dataclasses.replace(run_cfg(*a, **kw), retry_s=ROBUST["retry_s"],
                                                              pictures=False, fw_args=run_cfg(*a, **kw).fw_args + FW_ROBUST)
        src = _teacher(o.teacher)
        tch, taught, _ = cpg_teacher(src, o.out)
        # as hil.demo.prepare() sets them: the teacher as taught, its servo loop and its reflex
        o = dataclasses.replace(o, teacher=taught, loop=teacher_loop(src), heading_reflex=teacher_reflex(src))
        try:
            L = stage.learn(o, tch)
        finally:
            stage._run_cfg = run_cfg
        return o.out / "learn" / "bus.log", L.summary

    return [("stand_5s", hil("stand", scenario="stand", seconds=5.0)),
            ("play_walk6_10s", hil("play", scenario="play", seconds=10.0, teacher=walk6)),
            ("learn_walk6_60s", hil("learn", scenario="learn", seconds=60.0, teacher=walk6, nv_dir=nv)),
            ("free_walk6_10s", hil("free", scenario="free", seconds=10.0, teacher=walk6, nv_dir=nv)),
            ("demo_learn", demo_learn)]


def measure(only: list[str] | None = None) -> dict[str, Any]:
    port = 45000 + os.getpid() % 5000
    out: dict[str, Any] = {}
    want = set(only or [])
    if "free_walk6_10s" in want:
        want.add("learn_walk6_60s")   # free loads what learn stored
    with tempfile.TemporaryDirectory(prefix="buslog_golden_") as t:
        for name, go in scenarios(Path(t), port):
            if want and name not in want:
                continue
            w0 = time.perf_counter()
            log, s = go()
            d = _digest(log)
            d.update(wall_s=round(time.perf_counter() - w0, 2), ticks=s.get("ticks"), sync_retries=s.get("sync_retries"),
                     frames_on_bus=s.get("frames_on_bus"))
            out[name] = d
            print(f"{name}: {d['sha256'][:16]} {d['lines']} lines, {d['ticks']} ticks, "
                  f"retries {d['sync_retries']}, {d['wall_s']} s wall", flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tests.hil.buslog_golden", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record", help="run the scenarios, write their digests")
    r.add_argument("--out", type=Path, required=True)
    c = sub.add_parser("check", help="run the scenarios, compare with recorded digests")
    c.add_argument("digests", type=Path)
    for p in (r, c):
        p.add_argument("--only", nargs="*", help="only these scenarios")
    args = ap.parse_args(argv)
    if args.cmd == "check":
        try:
            want = json.loads(args.digests.read_text())
        except (OSError, ValueError) as exc:
            print(f"buslog_golden: {args.digests}: {exc}", file=sys.stderr)
            return 2
    got = measure(args.only)
    if args.cmd == "record":
        if args.only and args.out.exists():   # a part recorded again: the others are kept
            got = {**json.loads(args.out.read_text()), **got}
        tmp = args.out.with_name(f".{args.out.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(got, indent=2, sort_keys=True) + "\n")
        os.replace(tmp, args.out)
        print(f"wrote {args.out}")
        return 0
    bad = 0
    for name, d in got.items():
        w = want.get(name)
        if w is None:
            print(f"{name}: not in {args.digests}")
            bad += 1
        elif d["sync_retries"] or w.get("sync_retries"):
            print(f"{name}: SYNC retries ({d['sync_retries']} now, {w.get('sync_retries')} recorded): not compared")
            bad += 1
        elif d["sha256"] != w["sha256"]:
            print(f"{name}: DIFFERS ({d['lines']} lines, recorded {w['lines']})")
            bad += 1
        else:
            print(f"{name}: identical ({d['lines']} lines)")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
