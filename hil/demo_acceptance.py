"""Stage 3 of the demo (hil/demo.py): the acceptance walks from N start conditions, each against the
verdict, beside the teacher itself played open loop from the same start."""
from __future__ import annotations

import dataclasses
import math
import sys
from typing import Any, Sequence

from tqdm import tqdm

from hil.demo_learn import Stored
from hil.demo_clock import StageClock
from hil.demo_options import GOAL_M, SERVER_HEADING_SPAN, DemoOptions, _say, limits, world_options
from hil.demo_plots import acceptance_plot
from hil.demo_teacher import teacher_ramp_s
from hil.demo_walk import _walk_json, server_line, walk
from sim.world import World
from teachers.walk_eval import play, start_conditions, teacher_targets


def server_conditions(conds: Sequence[Any]) -> list[Any]:
    """The start conditions on the server: the same seeded joint offsets while settling, the heading
    brought within +-SERVER_HEADING_SPAN of the lane ((h mod 2 span) - span; the nominal start stays
    at 0), no push (the server has no external force for an agent)."""
    out = []
    for c in conds:
        h = 0.0 if c.index == 0 else (c.heading_deg % (2 * SERVER_HEADING_SPAN)) - SERVER_HEADING_SPAN
        out.append(dataclasses.replace(c, heading_deg=h, push_n=(0.0, 0.0, 0.0), push_s=0.0))
    return out


def open_loop(o: DemoOptions, tch: Any, cond: Any, phase0: float) -> Any:
    """The teacher itself played open loop in the simulator (no bus, no controller) from the same
    start condition, blended in as the soft start does: what the CPG walk is to be compared with."""
    w = World(world_options(o))
    return play(w, teacher_targets(tch, w.joint_names), o.walk_s, dataclasses.replace(cond, phase0=phase0),
                ramp_s=teacher_ramp_s(tch), reflex=o.heading_reflex)


def acceptance_stage(o: DemoOptions, tch: Any, stored: Stored, report: dict[str, Any], do_walk: bool,
                     acceptance_fails: bool, clock: StageClock) -> int:
    """Stage 3: the walk from o.starts start conditions, each against the verdict; returns the exit status."""
    nv_dir, posture, t_store = stored.nv_dir, stored.posture, stored.t_store
    rc = 0
    min_speed, max_drift = limits(o)
    _say(f"demo: {'3/3 ' if do_walk else ''}acceptance: {o.starts} start conditions (teachers.walk_eval, seed {o.seed}"
         + (f"; on the server each on the lane, heading within +-{SERVER_HEADING_SPAN:g} deg of it, no push"
            if o.sim == "simspark" else "") + f"), each up to "
         f"{o.walk_m:g} m: no fall, |lateral drift| <= {max_drift:g} m, speed >= {min_speed:g} m/s")
    walks = []
    conds = start_conditions(o.starts, o.seed)
    if o.sim == "simspark":
        conds = server_conditions(conds)
    for c in tqdm(conds, desc="acceptance", unit="walk", disable=not (o.progress and sys.stderr.isatty())):
        clock.mark("prepare")
        w = walk(o, tch, nv_dir, posture, t_store, o.out / f"start{c.index}", f"start {c.index}", cond=c, pictures=False)
        clock.mark("acceptance: HIL walks")
        w.summary["start_heading_deg"] = c.heading_deg
        ok, why = w.verdict(o.walk_m)
        walks.append(w)
        _say(f"  start {c.index}: beam heading {c.heading_deg:.1f} deg, leg joint offsets up to "
             f"{max([abs(v) for v in c.joint_offset.values()] or [0.0]):.3f} rad while settling, push "
             f"{math.hypot(c.push_n[0], c.push_n[1]):.1f} N x {c.push_s:.2f} s at {c.push_at_s:.2f} s")
        _say(f"  start {c.index}: {w.line()} -> {'PASS' if ok else 'FAIL: ' + '; '.join(why)}")
        if o.sim == "simspark":
            _say(f"  start {c.index}: {server_line(w)}")
        if o.compare_open_loop:
            clock.mark("acceptance: HIL walks")
            r = open_loop(o, tch, c, w.phase0)
            clock.mark("acceptance: open-loop teacher")
            ol = (f"25 m in {r.t_goal:.2f} s ({GOAL_M / r.t_goal:.3f} m/s), lateral drift {r.lateral_at_goal:+.2f} m"
                  if r.t_goal else f"{r.distance:.2f} m in {r.duration:.2f} s")
            how = "open loop" if o.heading_reflex is None else "with the reflex's double model (teachers.heading)"
            _say(f"  start {c.index}: the teacher itself, {how} (no bus, no CPG): {ol}, "
                 f"falls {int(r.fell)}")
            w.summary["open_loop"] = {"t_goal": r.t_goal, "lateral_at_goal": r.lateral_at_goal, "fell": r.fell,
                                      "distance": r.distance, "duration": r.duration}
        if not ok and acceptance_fails:
            rc = 1
    clock.mark("acceptance: HIL walks")
    acceptance_plot(walks, o.out / "acceptance_paths.png", max_drift)
    clock.mark("acceptance: figure")
    passed = sum(w.verdict(o.walk_m)[0] for w in walks)
    best = max(walks, key=lambda w: w.speed if w.reached and not w.fell else 0.0)
    report["acceptance"] = {"starts": [_walk_json(w) for w in walks], "passed": passed,
                            "best_speed": best.speed}
    _say(f"demo: acceptance {passed}/{len(walks)} passed; best speed {best.speed:.3f} m/s ({best.label})")
    return rc
