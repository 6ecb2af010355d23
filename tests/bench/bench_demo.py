"""The demo's figures (hil/demo.py): learning over the HIL and the 25 m walk on the CPG alone.

  demo_learning_sim_s       simulated time from the first teacher sample on the bus to F = 0
  demo_learning_wall_s      wall time of the same (this machine, lockstep, physics included)
  paper_learning_s          the paper's learning time, 1.5 h, for comparison
  demo_handover_step_ratio  largest servo-target step per tick through the handover / the
                            teacher's own largest step per tick (1 = no jerk beyond the gait's own)
  demo_distance_m, demo_time_s, demo_speed_m_s, demo_lateral_drift_m, demo_heading_change_deg,
  demo_falls                the walk: until 25 m, a fall or 60 s simulated
  demo_walk_wall_s          wall time of the walk
  demo_acceptance_passed    of the 5 acceptance walks (teachers.walk_eval's held-out start conditions):
                            25 m, no fall, |lateral drift| <= 1.5 m, >= 0.8 m/s
  demo_acceptance_speed_min_m_s, demo_acceptance_speed_best_m_s, demo_acceptance_lateral_max_m

Runs the demo once (default teacher, robot on the test stand while learning) in a temporary folder.
"""
from __future__ import annotations

import contextlib
import io
import os
import sys
import tempfile
from pathlib import Path

from tests.bench.common import report

PAPER_LEARNING_S = 1.5 * 3600   # the paper: learning took 1.5 h


def main() -> int:
    from hil.demo import DemoError, DemoOptions, default_teacher, run_demo
    from hil.firmware import FW_BIN
    if not FW_BIN.exists():
        print(f"bench_demo: {FW_BIN} not built", file=sys.stderr)
        return 1
    with tempfile.TemporaryDirectory(prefix="bench_demo_") as tmp:
        from teachers.walk_eval import HELD_OUT_SEED
        o = DemoOptions(teacher=default_teacher(), out=Path(tmp), bus="udp", port=58000 + os.getpid() % 1000,
                        progress=False, starts=5, seed=HELD_OUT_SEED, compare_open_loop=False)
        buf = io.StringIO()
        try:
            with contextlib.redirect_stdout(buf):
                _, rep = run_demo(o)
        except DemoError as e:
            print(f"bench_demo: {e}", file=sys.stderr)
            return 1
    L, W = rep["learn"], rep["walk"]
    print(f"bench_demo: teacher {rep['teacher']}; {W['line']}", flush=True)
    report("demo_learning_sim_s", float(L["sim_s"]), "s")
    report("demo_learning_wall_s", float(L["wall_s"]), "s")
    report("paper_learning_s", int(PAPER_LEARNING_S), "s")
    h = L["handover"]
    report("demo_handover_step_ratio", float(h["max_step"] / h["teacher_max_step"]), "x")
    report("demo_distance_m", float(W["distance_m"]), "m")
    report("demo_time_s", float(W["time_s"]), "s")
    report("demo_speed_m_s", float(W["speed_m_s"]), "m/s")
    report("demo_lateral_drift_m", float(W["lateral_m"]), "m")
    report("demo_heading_change_deg", float(W["heading_change_deg"]), "deg")
    report("demo_falls", int(W["fell"]), "falls")
    report("demo_walk_wall_s", float(W["wall_s"]), "s")
    A = rep["acceptance"]["starts"]
    report("demo_acceptance_passed", sum(bool(a["pass"]) for a in A), "walks")
    report("demo_acceptance_speed_min_m_s", min(float(a["speed_m_s"]) for a in A), "m/s")
    report("demo_acceptance_speed_best_m_s", float(rep["acceptance"]["best_speed"]), "m/s")
    report("demo_acceptance_lateral_max_m", max(abs(float(a["lateral_m"])) for a in A), "m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
