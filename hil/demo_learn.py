"""Stage 1 of the demo (hil/demo.py): learn the teacher over the HIL, measure the handover on the
bus, store the learned parameters (or find those of an earlier run)."""
from __future__ import annotations

import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from hil import signals
from hil.bustrace import read_bus_log
from hil.demo_clock import StageClock
from hil.demo_options import DemoError, DemoOptions, _run_cfg, _say
from hil.demo_plots import handover_plot
from hil.gantry import Gantry
from hil.run import run_hil
from hil.shadow import shadow
from sim.base import atomic
from teachers.playback import LoopedTeacher


@dataclasses.dataclass
class Learned:
    nv_dir: Path
    t_free: float              # simulated s from the first teacher sample to F = 0
    wall_free: float           # wall s of the run up to F = 0
    store_index: int           # 0-based tick index whose output a loaded controller starts with
    start_posture: dict[str, float]
    t_store: float             # teacher time of that tick (phase reference of the walk)
    handover: dict[str, Any]
    shadow_mismatch: int
    shadow_compared: int
    omega: float
    summary: dict[str, Any]
    shadow_trace: Any = None   # teachers.trace.LearnTrace of the shadow controller
    bus: Any = None            # hil.bustrace.BusTrace of the learning run
    teacher_full: Any = None   # (n, m) the teacher at every tick instant


def learn(o: DemoOptions, tch: Any) -> Learned:
    out = o.out / "learn"
    state: dict[str, Any] = {"t_free": None, "wall0": None, "wall_free": None}

    def on_tick(a: Any) -> None:
        if state["wall0"] is None:
            state["wall0"] = time.perf_counter()
        if state["t_free"] is None and int(a.status["mode"]) == 3:
            state["t_free"] = a.t
            state["wall_free"] = time.perf_counter() - state["wall0"]

    def stop(world: Any) -> bool:
        return state["t_free"] is not None and world.time >= state["t_free"] + max(o.after_s, 1.5 * tch.period)

    # on the stand the robot settles standing straight (the held joints at their posture) and is lifted
    # at once: a gait's first posture need not even stand (a mid-stride split falls while settling)
    stand_pose = {j: float(tch.column(j)[0]) for j in tch.joints if float(np.ptp(tch.column(j))) < 1e-9}
    cfg = _run_cfg(o, scenario="learn", seconds=o.learn_s + o.after_s + tch.period, out=out, store_slot=0, gif=False,
                   store_phase=o.start_phase, start_posture=stand_pose if o.learn_on == "stand" else None,
                   plant_wrap=(lambda w: Gantry(w)) if o.learn_on == "stand" else None, stop_when=stop)
    res = run_hil(cfg, on_tick=on_tick)
    for line in res.lines:
        _say("  " + line)
    if res.interrupted is not None:
        raise signals.Interrupted(res.interrupted)   # its outputs are complete; the demo stops
    if not res.ok:
        raise DemoError(f"learning run failed: {res.error}")
    if state["t_free"] is None:
        st = res.summary.get("ctrl_status") or {}
        raise DemoError(f"the controller did not reach free running within --learn-s {o.learn_s:g} s (mode "
                        f"{st.get('mode')}, stage {st.get('stage')}, error {st.get('error')})", 3)
    bt = read_bus_log(out / "bus.log")
    joints = tuple(tch.joints)
    rhythm = "rlj3" if "rlj3" in joints else joints[0]
    full = LoopedTeacher(tch).at(bt.t)
    sh = shadow(bt, joints, rhythm, tch.period, full)
    stores = [k for k, cmd, _ in bt.commands if cmd == 4]
    if not stores:
        raise DemoError("learning run: no store command on the bus")
    # the store is done before the tick it precedes: a loaded controller's first output is that tick's
    store_index = stores[0] - 1
    cols = [bt.col(j) for j in joints]
    posture = {j: float(bt.targets[store_index, c]) for j, c in zip(joints, cols)}
    return Learned(out / "nv", float(state["t_free"]), float(state["wall_free"]), store_index, posture,
                   float(bt.t[store_index]), handover_figures(bt, joints, full, state["t_free"], tch.period),
                   sh.mismatched_ticks, sh.compared_ticks, float(res.summary["ctrl_status"]["omega"]),
                   res.summary, sh.trace, bt, full)


def handover_figures(bt: Any, joints: Sequence[str], full: np.ndarray, t_free: float, period: float) -> dict[str, Any]:
    """The handover, measured on the bus: where the targets leave the teacher (the blend) up to
    F = 0 plus 2 periods; the largest target step per tick there against the teacher's own
    largest step per tick (over a whole period), and the largest difference between a target
    step and the teacher's step at the same instant."""
    cols = [bt.col(j) for j in joints]
    tg = bt.targets[:, cols]
    tb = bt.teacher[:, cols]
    k_free = int(np.searchsorted(bt.t, t_free - 1e-9))
    dev = np.abs(tg - tb) > 1.5e-4   # beyond the wire's rounding: no longer the teacher passed through
    dev[np.isnan(tb)] = True
    first = np.flatnonzero(dev.any(axis=1))
    k_blend = int(first[0]) if first.size else k_free
    per = max(2, int(round(period / bt.tick_s)))
    lo, hi = max(1, k_blend - per), min(bt.n, k_free + 2 * per + 1)
    steps = np.abs(np.diff(tg[lo - 1:hi], axis=0))
    t_steps = np.abs(np.diff(full[lo - 1:hi], axis=0))
    own = np.abs(np.diff(full[: max(per + 1, k_blend)], axis=0)).max(axis=0)
    excess = np.abs(np.diff(tg[lo - 1:hi], axis=0) - np.diff(full[lo - 1:hi], axis=0))
    j = int(np.argmax(steps.max(axis=0)))
    return {"t_blend": float(bt.t[k_blend]), "t_free": float(t_free), "window": [float(bt.t[lo]), float(bt.t[hi - 1])],
            "max_step": float(steps.max()), "max_step_joint": joints[j],
            "teacher_max_step": float(own.max()), "teacher_max_step_joint": joints[int(np.argmax(own))],
            "per_joint_max_step": {jn: float(v) for jn, v in zip(joints, steps.max(axis=0))},
            "per_joint_teacher_step": {jn: float(v) for jn, v in zip(joints, own)},
            "max_excess_step": float(excess.max()), "teacher_step_in_window": float(t_steps.max())}


@dataclasses.dataclass
class Stored:
    """The learned parameters the walks start from: the firmware's store and the tick they were stored at."""
    nv_dir: Path
    posture: dict[str, float]   # the servo targets of that tick (a hard start settles in them)
    t_store: float              # teacher time of that tick (phase reference of the walk)


def learn_stage(o: DemoOptions, tch: Any, held: Sequence[str], report: dict[str, Any], clock: StageClock) -> Stored:
    """Stage 1: learn over the HIL, report it (fig 2, the handover), keep learned.json beside the store."""
    # teachers.plots imports matplotlib (seconds): only when a figure is drawn, not for `python -m hil --help`
    from teachers.plots import plot_fig2
    joints = tuple(tch.joints)
    _say(f"demo: 1/3 learning over the HIL, robot {'held on the test stand' if o.learn_on == 'stand' else 'on the ground'}")
    clock.mark("prepare")
    learned = learn(o, tch)
    clock.mark("learn: HIL run", learned.summary.get("wall_seconds") or 0.0)
    clock.mark("learn: bus log, shadow")
    h = learned.handover
    report["learn"] = {"sim_s": learned.t_free, "wall_s": learned.wall_free, "omega": learned.omega,
                       "handover": h, "shadow_mismatched_ticks": learned.shadow_mismatch,
                       "shadow_compared_ticks": learned.shadow_compared, "store_tick_index": learned.store_index,
                       "t_store": learned.t_store, "fell_while_learning": bool(learned.summary["fell"])}
    _say(f"demo: learning time {learned.t_free:.2f} s simulated, {learned.wall_free:.2f} s wall "
         f"(teacher on the bus until the controller no longer needed it; the paper: 1.5 h); "
         f"omega {learned.omega:.3f} rad/s (teacher {2 * math.pi / tch.period:.3f})")
    _say(f"demo: handover: targets leave the teacher at {h['t_blend']:.2f} s (blend), F = 0 at {h['t_free']:.2f} s; "
         f"largest target step {h['max_step']:.4f} rad/tick ({h['max_step_joint']}) against the teacher's own "
         f"largest {h['teacher_max_step']:.4f} rad/tick ({h['teacher_max_step_joint']}): ratio "
         f"{h['max_step'] / h['teacher_max_step']:.3f}; largest difference from the teacher's step at the same "
         f"instant {h['max_excess_step']:.4f} rad")
    _say(f"demo: shadow controller (the same core fed with the bus's inputs) = firmware on "
         f"{learned.shadow_compared - learned.shadow_mismatch}/{learned.shadow_compared} ticks, bit for bit")
    plot_fig2(learned.shadow_trace, o.out / "fig2_rhythm.png",
              title=f"Learning over the HIL: rhythm generator vs {joints[learned.shadow_trace.rhythm_joint]} "
                    "from the bus (cf. the paper's figure 2)")
    handover_plot(learned, [j for j in joints if j not in held], o.out / "handover.png")
    clock.mark("learn: figures")
    nv_dir, posture, t_store = learned.nv_dir, learned.start_posture, learned.t_store
    meta = {"posture": posture, "t_store": t_store, "teacher": str(o.teacher), "period": tch.period}
    with signals.deferred():
        atomic.write_text(o.out / "learned.json", json.dumps(meta, indent=2))
    return Stored(nv_dir, posture, t_store)


def stored_parameters(o: DemoOptions) -> Stored:
    """No learning (python -m hil acceptance): the store and learned.json of an earlier demo."""
    nv_dir = o.nv_dir or (o.out / "learn" / "nv")
    mpath = nv_dir.parent.parent / "learned.json"
    if not nv_dir.is_dir() or not any(nv_dir.iterdir()):
        raise DemoError(f"{nv_dir}: no stored parameters (run python -m hil demo first)", 2)
    if not mpath.exists():
        raise DemoError(f"{mpath}: missing (written by python -m hil demo next to learn/)", 2)
    meta = json.loads(mpath.read_text())
    if Path(meta["teacher"]).resolve() != Path(o.teacher).resolve():
        _say(f"demo: note: the stored parameters were learned from {meta['teacher']}")
    posture, t_store = {k: float(v) for k, v in meta["posture"].items()}, float(meta["t_store"])
    return Stored(nv_dir, posture, t_store)
