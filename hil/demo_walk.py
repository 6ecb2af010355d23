"""Stage 2 of the demo (hil/demo.py): a walk from standing on the stored parameters (also each
acceptance start), its measurements and its figures."""
from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import Any, Optional, Sequence

import numpy as np

from hil import signals
from hil.demo_learn import Stored
from hil.demo_clock import StageClock
from hil.demo_options import GOAL_M, MAX_DRIFT_M, MIN_SPEED, DemoError, DemoOptions, _run_cfg, _say, limits
from hil.demo_plots import walk_fig3
from hil.demo_teacher import teacher_ramp_s
from hil.reflex_plot import reflex_plot
from hil.run import run_hil
from hil.softstart import SoftStart
from sim import render
from sim.base.robot import TICK_S
from sim.bus.protocol import Protocol
from sim.model import load_model
from sim.record import load_recording
from sim.rollout import outcome
from teachers.playback import LoopedTeacher


@dataclasses.dataclass
class Walk:
    label: str
    distance: float
    time: float                # s: when walk_m was reached, else the duration
    reached: bool
    lateral: float             # m, at the goal (or the end)
    heading_deg: float
    fell: bool
    fall_time: Optional[float]
    first_step: float          # rad: largest jump of the first target from the settled posture
    wall_s: float
    out: Path
    summary: dict[str, Any]
    lines: list[str] = dataclasses.field(default_factory=list)
    t_cpg: float = 0.0         # s: from here on the CPG alone (after the soft start's ramp)
    phase0: float = 0.0        # teacher phase (periods) at t = 0 of the soft start
    cpg_part: tuple[float, float] = (0.0, 0.0)   # m, s walked on the CPG alone (after t_cpg)
    limits: tuple[float, float] = (MIN_SPEED, MAX_DRIFT_M)   # m/s, m: the verdict's speed and drift limits

    @property
    def speed(self) -> float:
        return self.distance / self.time if self.time > 0 else 0.0

    def line(self) -> str:
        return (f"walked {self.distance:.2f} m in {self.time:.2f} s ({self.speed:.3f} m/s), "
                f"lateral drift {self.lateral:+.2f} m, falls {int(self.fell)}")

    def verdict(self, goal: float = GOAL_M) -> tuple[bool, list[str]]:
        why = []
        if self.fell:
            why.append(f"fell at {self.fall_time:.2f} s")
        if not self.reached:
            why.append(f"did not reach {goal:g} m")
        min_speed, max_drift = self.limits
        if abs(self.lateral) > max_drift:
            why.append(f"lateral drift {abs(self.lateral):.2f} m > {max_drift:g} m")
        if self.speed < min_speed:
            why.append(f"speed {self.speed:.3f} m/s < {min_speed:g} m/s")
        return not why, why


def reflex_fw_args(o: DemoOptions) -> tuple[str, ...]:
    """cpgwalk-fw's options for the walks' heading reflex (firmware/core/hdg.h)."""
    return ("--heading-reflex", o.heading_reflex.option()) if o.heading_reflex is not None else ()


def walk(o: DemoOptions, tch: Any, nv_dir: Path, posture: dict[str, float], t_store: float, out: Path, label: str,
         cond: Any = None, pictures: bool = True) -> Walk:
    """One walk from standing on the stored parameters. Soft start (default): the teacher player
    blends the robot into the gait and hands over to the CPG (hil/softstart.py); else the loaded
    CPG runs from the first tick, the robot settled in its first posture (`posture`)."""
    joints = tuple(tch.joints)
    held = {j: float(tch.column(j)[0]) for j in joints if float(np.ptp(tch.column(j))) < 1e-9}
    soft = SoftStart(Protocol(), tch, joints, held, t_store, ramp_s=teacher_ramp_s(tch)) if o.soft_start else None
    start = dict(held) if soft is not None else dict(posture)
    pushes: list[tuple[int, Any]] = []
    heading = 0.0
    if cond is not None:
        heading = cond.heading_deg
        for j, v in cond.joint_offset.items():
            start[j] = start.get(j, 0.0) + v
        if cond.push_s > 0:
            pushes.append((int(round(cond.push_at_s / TICK_S)) + 1, cond))
    goal: dict[str, Any] = {"t": None, "lat": None, "dist": None}

    def before(k: int, world: Any) -> None:
        for kp, c in pushes:
            if k == kp:
                world.push(c.push_n, c.push_s)

    def stop(world: Any) -> bool:
        r = outcome(world)
        if goal["t"] is None and r.distance >= o.walk_m:
            goal.update(t=world.time, lat=r.lateral, dist=r.distance)
            return True
        return bool(world.fallen)

    cfg = _run_cfg(o, True, scenario="free", seconds=o.walk_s, out=out, nv_dir=nv_dir, load_slot=0, heading_deg=heading,
                   start_posture=start, before_tick=before, stop_when=stop, pictures=pictures, gif=o.gif and pictures,
                   extra=soft, fw_load=soft is None, fw_args=reflex_fw_args(o))
    w0 = time.perf_counter()
    res = run_hil(cfg)
    wall = time.perf_counter() - w0
    if res.interrupted is not None:
        raise signals.Interrupted(res.interrupted)
    if not res.ok:
        raise DemoError(f"{'the walk' if label == 'walk' else 'the walk from ' + label} failed: {res.error}")
    s = res.summary
    tg = np.array([x[5] for x in res.trace]) if res.trace else np.zeros((0, len(joints)))
    if soft is not None:
        kh = soft.handover_tick   # step of the targets into the CPG's first tick
        step = float(np.max(np.abs(tg[kh - 1] - tg[kh - 2]))) if tg.shape[0] >= kh else float("nan")
        t_cpg = soft.t_handover
    else:
        step = max((abs(v - start.get(j, 0.0)) for j, v in zip(joints, tg[0])), default=float("nan")) if tg.size else float("nan")
        t_cpg = 0.0
    reached = goal["t"] is not None
    dist = float(goal["dist"]) if reached else float(s["distance_m"])
    t_end = float(goal["t"]) if reached else float(s["sim_seconds"])
    if s["fell"] and s.get("fall_time_s") is not None:
        t_end = float(s["fall_time_s"])
    lat = float(goal["lat"]) if reached else float(s["lateral_m"])
    # the part on the CPG alone: from the handover to the end, along the start heading
    rec = load_recording(out / "run.npz")
    tr, tp = rec.field("time"), rec.field("torso_pos")
    x0, y0, h0 = rec.meta["start"]
    fwd = (tp[:, 0] - x0) * math.cos(math.radians(h0)) + (tp[:, 1] - y0) * math.sin(math.radians(h0))
    k = int(np.searchsorted(tr, t_cpg + 1e-9))
    cpg_part = (float(dist - fwd[min(k, fwd.size - 1)]), float(t_end - t_cpg))
    return Walk(label, dist, t_end, reached, lat, float(s["heading_change_deg"]), bool(s["fell"]), s.get("fall_time_s"),
                step, wall, out, s, res.lines, t_cpg, (soft.offset / soft.period) if soft is not None else 0.0,
                cpg_part, limits(o))


def actuator_limits(npz: Path, joints: Sequence[str], t_from: float) -> dict[str, dict[str, float]]:
    """What the simulator says about the servos during the walk (from t_from on), per joint: the
    share of steps at the velocity clamp (|commanded velocity| within 0.1 % of max_speed), at the
    motor's torque limit (|effort| >= 95 % of FMax), and the tracking error target - angle (RMS).
    A servo at its limits cannot follow a faster or larger gait: that bounds the walking speed."""
    rec = load_recording(npz)
    model = load_model()
    names = list(rec.meta["joint_names"])
    sel = rec.field("time") >= t_from
    cmd, eff, q, tg = (rec.field(f)[sel] for f in ("cmd", "effort", "q", "target"))
    out = {}
    for j in joints:
        i = names.index(j)
        jm = model.joints[i]
        out[j] = {"at_speed_limit_pct": float(100 * np.mean(np.abs(cmd[:, i]) >= 0.999 * jm.max_speed)),
                  # the server reports no joint torque (NaN in its recording)
                  "at_torque_limit_pct": (float(100 * np.mean(np.abs(eff[:, i]) >= 0.95 * jm.fmax))
                                          if np.all(np.isfinite(eff[:, i])) else None),
                  "tracking_rms_rad": float(np.sqrt(np.mean((tg[:, i] - q[:, i]) ** 2)))}
    return out


def server_line(w: Walk) -> str:
    """A walk on the server: the ground truth it was measured with, beside the pose estimate."""
    s = w.summary
    est, err, tr = s.get("estimate") or {}, s.get("estimate_error") or {}, s.get("truth") or {}
    if s.get("pose") != "truth" or not est:
        return "measured by the pose estimate (no monitor: no ground truth)"
    pct = err.get("distance_pct")
    return (f"ground truth (monitor) from ({tr['start'][0]:+.2f}, {tr['start'][1]:+.2f}, {tr['start'][2]:+.1f} deg); "
            f"pose estimate {est['distance_m']:.2f} m, lateral {est['lateral_m']:+.2f} m, falls {int(est['fell'])}: error "
            f"{err['distance_m']:+.3f} m" + (f" ({pct:+.2f} %)" if pct is not None else "")
            + f", lateral {err['lateral_m']:+.3f} m, heading {err['heading_deg']:+.1f} deg")


def _walk_json(w: Walk) -> dict[str, Any]:
    ok, why = w.verdict()
    return {"label": w.label, "distance_m": w.distance, "time_s": w.time, "speed_m_s": w.speed, "reached": w.reached,
            "lateral_m": w.lateral, "heading_change_deg": w.heading_deg, "fell": w.fell, "fall_time_s": w.fall_time,
            "first_step_rad": w.first_step, "t_cpg_s": w.t_cpg, "cpg_alone_m": w.cpg_part[0], "cpg_alone_s": w.cpg_part[1], "wall_s": w.wall_s, "pass": ok, "why": why, "line": w.line(),
            "open_loop": w.summary.get("open_loop"), "pose": w.summary.get("pose"),
            "estimate": w.summary.get("estimate"), "estimate_error": w.summary.get("estimate_error"),
            "truth_start": (w.summary.get("truth") or {}).get("start")}


def walk_stage(o: DemoOptions, tch: Any, held: Sequence[str], stored: Stored, report: dict[str, Any],
               clock: StageClock) -> Walk:
    """Stage 2: the walk from standing on the stored parameters, its figures and its report."""
    joints = tuple(tch.joints)
    nv_dir, posture, t_store = stored.nv_dir, stored.posture, stored.t_store
    _say(f"demo: 2/3 walking from standing, a fresh controller with the stored parameters, up to {o.walk_m:g} m "
         f"or {o.walk_s:g} s" + (" (soft start: the teacher blends the robot into the gait, then the CPG alone)"
                                  if o.soft_start else " (the CPG alone from the first tick)"))
    clock.mark("prepare")
    main_walk = walk(o, tch, nv_dir, posture, t_store, o.out / "walk", "walk")
    clock.mark("walk: HIL run")
    for line in main_walk.lines:
        _say("  " + line)
    if o.sim == "simspark":
        _say(f"demo: walk on the server: {server_line(main_walk)}")
    if main_walk.time < main_walk.t_cpg + TICK_S - 1e-9:   # not one tick on the CPG alone
        how = f"fell at {main_walk.time:.2f} s" if main_walk.fell else f"ended at {main_walk.time:.2f} s (--walk-s)"
        raise DemoError(f"the walk {how}, before the stored CPG took over at {main_walk.t_cpg:.2f} s (the soft "
                        f"start's blend-in): nothing was walked on the CPG alone; see {main_walk.out}")
    rec = load_recording(main_walk.out / "run.npz")
    render.snapshot_strip(rec, o.out / "fig5_strip.png", n=8)
    render.path_plot(rec, o.out / "path.png",
                     title=f"walk on the CPG (teacher off from {main_walk.t_cpg:.2f} s)\n{main_walk.line()}")
    rms = walk_fig3(main_walk.out / "bus.log", tch, t_store, main_walk.t_cpg, joints, o.out / "fig3_joints.png")
    if o.heading_reflex is not None:
        reflex_plot(main_walk.out, o.heading_reflex, o.out / "reflex.png", main_walk.t_cpg)
    lim = actuator_limits(main_walk.out / "run.npz", [j for j in joints if j not in held], main_walk.t_cpg + 1.0)
    report["walk"] = {**_walk_json(main_walk), "rms_pct_vs_teacher": rms, "actuator_limits": lim}
    own = float(np.abs(np.diff(LoopedTeacher(tch).at(np.arange(0.0, 20 * tch.period, TICK_S)), axis=0)).max())
    if o.soft_start:
        _say(f"demo: walk start: the teacher blends the robot from standing into the gait over "
             f"{teacher_ramp_s(tch):g} s, then at {main_walk.t_cpg:.2f} s the stored CPG takes over (load + "
             f"free_run) and the teacher is off: target step there {main_walk.first_step:.4f} rad/tick "
             f"(the teacher's own largest {own:.4f})")
    else:
        _say(f"demo: walk start: first CPG target {main_walk.first_step:.4f} rad from the settled posture")
    clock.mark("walk: figures")
    _say("demo: CPG servo targets vs the teacher (phase of the stored state, bus log): RMS "
         + ", ".join(f"{j} {v:.2f} %" for j, v in rms.items() if v is not None) + " of amplitude"
         + ("; held: " + ", ".join(j for j, v in rms.items() if v is None) if None in rms.values() else ""))
    _say("demo: servos during the walk (the simulator): at the velocity limit / at the torque limit / tracking RMS: "
         + ", ".join(f"{j} {v['at_speed_limit_pct']:.0f} % / "
                     + ("n/a" if v['at_torque_limit_pct'] is None else f"{v['at_torque_limit_pct']:.0f} %")
                     + f" / {v['tracking_rms_rad']:.3f} rad" for j, v in lim.items()))
    _say(f"demo: distance {main_walk.distance:.2f} m, time {main_walk.time:.2f} s, average speed "
         f"{main_walk.speed:.3f} m/s, lateral drift {main_walk.lateral:+.2f} m, heading change "
         f"{main_walk.heading_deg:+.1f} deg, falls {int(main_walk.fell)}"
         + ("" if main_walk.reached else f" (did not reach {o.walk_m:g} m)") + f"; {main_walk.wall_s:.1f} s wall"
         + (f"; on the CPG alone (teacher off, from {main_walk.t_cpg:.2f} s): {main_walk.cpg_part[0]:.2f} m in "
            f"{main_walk.cpg_part[1]:.2f} s ({main_walk.cpg_part[0] / max(main_walk.cpg_part[1], 1e-9):.3f} m/s)"
            if main_walk.t_cpg > 0 else ""))
    return main_walk
