"""How well the agent-side servo tracks under the server's two-cycle delay, for a grid of gains and
leads, on our simulator's server loop or on a running rcssserver3d (the same device interface).

    python -m sim.simspark.servo_check --sim ode                       # our simulator, the server loop
    python -m sim.simspark.servo_check --sim simspark --port 3100      # a running server (one agent at a time)

Two experiments per setting, the robot standing on the ground (beamed at --beam, far from the
halfway line so that the referee leaves it alone):
- **step**: the head yaw hj1 steps 0 -> 1 rad and the head pitch hj2 0 -> 0.5 rad at t = 1 s (light
  joints: the servo's own response); overshoot (% of the step), time to within 5 % for good, and the
  mean absolute error over the second after the step.
- **walk**: a teacher (default teachers/walk6.csv, with its posture) blended in over 1 s and played
  for --seconds; the RMS of (perceived angle - the teacher's target at that instant) over the driven
  leg joints after the blend, and the distance walked (estimated on the server).

Leads: `plain` (P law on the perceived angle), `predict` (on the angle predicted for when the command
acts, q + dt v_previous), `ahead` (plain, the target taken 0.04 s ahead, as the independent gait on
the real server did), `predict+ahead2` (prediction and the target 0.02 s ahead). Prints one line per
setting and, with --json, writes all figures.
"""
from __future__ import annotations

import argparse
import json
import math
import re
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sim.trajectory import Trajectory, read_trajectory

from .joints import JOINT_NAMES

REPO = Path(__file__).resolve().parents[2]
DEFAULT_TEACHER = REPO / "teachers" / "walk6.csv"
LEADS = {"plain": (False, 0.0), "predict": (True, 0.0), "ahead": (False, 0.04), "predict+ahead2": (True, 0.02)}
STEP_AT = 1.0
STEPS = {"hj1": 1.0, "hj2": 0.5}


@dataclass
class Result:
    sim: str
    kp: float
    lead: str
    step_overshoot_pct: float
    step_settle_s: float
    step_mae_rad: float
    walk_rms_rad: float
    walk_rms_by_joint: dict[str, float]
    walk_distance_m: float
    walk_fell: bool

    def line(self) -> str:
        return (f"{self.sim:8s} kp {self.kp:4.0f} {self.lead:15s} step: overshoot {self.step_overshoot_pct:5.1f} %, "
                f"settled {self.step_settle_s:5.2f} s, MAE {self.step_mae_rad:.4f} rad | walk: RMS "
                f"{self.walk_rms_rad:.4f} rad, {self.walk_distance_m:+.2f} m" + (", FELL" if self.walk_fell else ""))


def _posture(path: Path) -> dict[str, float]:
    for line in path.read_text().splitlines():
        m = re.match(r"#\s*posture:\s*(\{.*\})\s*$", line)
        if m:
            return {str(k): float(v) for k, v in json.loads(m.group(1)).items()}
    return {}


def _run(make_device: Callable[[float, bool], Any], kp: float, lead: str, targets: Callable[[float], dict[str, float]],
         seconds: float) -> tuple[np.ndarray, np.ndarray, list[Any]]:
    predict, ahead = LEADS[lead]
    dev = make_device(kp, predict)
    try:
        f = dev.start()
        t0 = f.time
        ts, qs, frames = [], [], []
        while f.time - t0 < seconds - 1e-9:
            t = f.time - t0
            dev.set_targets(targets(t + 0.02 + ahead))     # answered now, meant for the next instant
            f = dev.step()
            ts.append(f.time - t0)
            qs.append([f.positions[n] for n in JOINT_NAMES])
            frames.append(f)
    finally:
        dev.close()
    return np.array(ts), np.array(qs), frames


def measure(make_device: Callable[[float, bool], Any], sim: str, kp: float, lead: str, teacher: Trajectory,
            posture: dict[str, float], seconds: float) -> Result:
    # step
    def step_targets(t: float) -> dict[str, float]:
        return {n: (v if t >= STEP_AT - 1e-9 else 0.0) for n, v in STEPS.items()}
    t, q, _ = _run(make_device, kp, lead, step_targets, STEP_AT + 1.0)
    over, settle, mae = [], [], []
    after = t >= STEP_AT - 1e-9
    for n, size in STEPS.items():
        y = q[:, JOINT_NAMES.index(n)]
        over.append(100 * max(0.0, (y[after].max() - size) / size))
        bad = np.nonzero(np.abs(y - size) > 0.05 * size)[0]
        last_bad = t[bad[-1]] if bad.size else STEP_AT
        settle.append(last_bad - STEP_AT + 0.02)
        mae.append(float(np.mean(np.abs(y[after] - size))))
    # walk
    names = list(JOINT_NAMES)
    driven = [n for n in teacher.joints]

    def walk_targets(t: float) -> dict[str, float]:
        a = min(1.0, max(0.0, t / 1.0))
        a = a * a * (3 - 2 * a)
        row = teacher.targets(names, np.array([t]))[0]
        out = {n: float(posture.get(n, 0.0)) for n in names}
        for n in driven:
            out[n] = a * float(row[names.index(n)])
        return out
    t, q, frames = _run(make_device, kp, lead, walk_targets, seconds)
    keep = t >= 1.5
    ref = np.array([[walk_targets(tt)[n] for n in driven] for tt in t[keep]])
    err = q[keep][:, [names.index(n) for n in driven]] - ref
    fell = any(getattr(f, "truth", None) and f.truth.get("fallen") for f in frames)
    last = frames[-1]
    if getattr(last, "truth", None):
        dist = float(np.linalg.norm(np.asarray(last.truth["position"])[:2] - np.asarray(frames[0].truth["position"])[:2]))
    else:
        p = last.pose.position
        dist = float(math.hypot(p[0], p[1]))
    return Result(sim, kp, lead, float(np.mean(over)), float(np.max(settle)), float(np.mean(mae)),
                  float(np.sqrt(np.mean(err ** 2))), {n: float(np.sqrt(np.mean(err[:, i] ** 2))) for i, n in enumerate(driven)},
                  dist, bool(fell))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m sim.simspark.servo_check", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--sim", choices=("ode", "simspark"), default="ode")
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=3100)
    ap.add_argument("--kp", default="15,20,25,30,35,40,45", help="gains, 1/s, comma-separated (kp*dt < 1)")
    ap.add_argument("--lead", default=",".join(LEADS), help=f"leads, comma-separated: {', '.join(LEADS)}")
    ap.add_argument("--teacher", type=Path, default=DEFAULT_TEACHER)
    ap.add_argument("--seconds", type=float, default=6.0, help="walk length, s (default 6)")
    ap.add_argument("--beam", default="-12,0,0", help="x,y,heading of the beam (default -12,0,0)")
    ap.add_argument("--json", type=Path, help="write the figures here")
    a = ap.parse_args(argv)
    try:
        kps = [float(v) for v in a.kp.split(",")]
        leads = a.lead.split(",")
        beam = tuple(float(v) for v in a.beam.split(","))
        if len(beam) != 3 or any(lead not in LEADS for lead in leads) or any(not 0 < k * 0.02 < 1 for k in kps):
            raise ValueError
    except ValueError:
        print("servo_check: --kp wants gains with 0 < kp*0.02 < 1, --lead names from "
              f"{', '.join(LEADS)}, --beam x,y,heading", file=sys.stderr)
        return 2
    try:
        teacher = read_trajectory(a.teacher, known_joints=JOINT_NAMES)
    except (OSError, ValueError) as e:
        print(f"servo_check: {e}", file=sys.stderr)
        return 1
    posture = _posture(a.teacher)

    if a.sim == "ode":
        from sim.options import WorldOptions
        from sim.world import World

        from .ode_device import OdeDevice

        def make(kp: float, predict: bool) -> Any:
            return OdeDevice(World(WorldOptions(agent_loop="server", servo_kp=kp, servo_predict=predict)),
                             beam=beam, settle_s=0.5)   # type: ignore[arg-type]
    else:
        from .device import SimSparkDevice

        def make(kp: float, predict: bool) -> Any:
            return SimSparkDevice(a.host, a.port, kp=kp, predict=predict, beam=beam)   # type: ignore[arg-type]
    results = []
    for kp in kps:
        for lead in leads:
            try:
                r = measure(make, a.sim, kp, lead, teacher, posture, a.seconds)
            except Exception as e:  # noqa: BLE001 - one line, then the next setting
                print(f"servo_check: kp {kp:g} {lead}: {type(e).__name__}: {e}".splitlines()[0], file=sys.stderr)
                continue
            print(r.line(), flush=True)
            results.append(r)
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps([asdict(r) for r in results], indent=1) + "\n")
    return 0 if results else 1


if __name__ == "__main__":
    sys.exit(main())
