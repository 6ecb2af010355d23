"""python -m hil demo: the whole product over the HIL - learn a walk from a teacher on the CAN bus,
hand over to the CPG, walk 25 m on the CPG alone; `--starts N` adds the acceptance walks.

    python -m hil demo                                   # learn (robot on the test stand), walk 25 m
    python -m hil demo --starts 5                        # ... and the 5 acceptance walks
    python -m hil demo --learn-on ground                 # learn while the teacher walks the robot
    python -m hil acceptance --nv-dir out/demo/learn/nv  # the acceptance walks from stored parameters
    python -m hil demo --sim simspark --launch-server --starts 10   # the walks on rcssserver3d (below)

1. learn (`hil run --scenario learn` machinery): bus, simulator and cpgwalk-fw come up; the
   teacher is streamed over CAN (CTRL_TEACH) to the controller, which learns online (its own
   adaptive oscillators, no optimizer) and passes the teacher through to the servos meanwhile;
   once it says the teacher is no longer needed it is switched to free running (F = 0) and its
   parameters are stored (CTRL_CMD store). By default the robot hangs on a test stand
   (hil/gantry.py) while it learns: the controller has no sensory input into the CPG, so what it
   learns does not depend on the robot (the same parameters come out of a run on the ground, where
   the open-loop teacher may walk the robot into a fall long before the CPG has locked: the example
   gait fell at 54.6 s of a learning run that locks at 80 s). The handover (teacher -> CPG output
   blend, then F = 0) is measured on the bus: the largest step of the servo targets per tick
   against the teacher's own largest step.
2. walk: the robot stands on the ground; a fresh controller, the stored parameters. Soft start
   (default, hil/softstart.py): the teacher player blends the robot from standing into the gait
   (1 s) through the controller's pass-through, then CTRL_CMD load + free_run at the tick whose
   teacher instant is the stored one (no jump); from there the CPG alone, no teacher on the bus,
   until 25 m, a fall or the time limit. --hard-start: cpgwalk-fw --load from the first tick, the
   robot settled in the CPG's first posture (many mid-stride postures do not survive that).
   The teacher's non-zero posture joints (metadata) are taught as constant columns: the firmware's
   home posture for the other joints is 0 and cannot be set from outside (see cpg_teacher).
3. acceptance (`--starts N`): the same walk from N start conditions (teachers.walk_eval: beam
   heading, leg joint offsets while settling, a small push), each against: no fall, lateral drift
   <= 1.5 m, average speed >= 0.8 m/s over the 25 m.

On the real server (`--sim simspark`, with `--launch-server` an installed rcssserver3d is started
for every run in a private network namespace; else a running one at --host/--server-port): the
learning stays on our simulator's test stand and the learned parameters (the firmware's store)
carry over to the walks on the server. Why: the controller has no sensory input into the CPG, so
what it learns does not depend on the robot (learning over the bus on the server gives the same
switch time, issue 12), and the server has no test stand to hold a robot that a half-learned CPG
would walk into a fall. The walks run on the server, placed on a lane by the trainer (a 25 m
straight centred on the 30 m x 20 m field), in PlayOn, measured by the server's own ground truth
(its monitor port; the pose estimate is reported beside it with its error); a referee move ends
a walk with an error. The acceptance starts there face the lane within +-15 deg and get no push
(the server has no external force for an agent); the verdict is issue 12's: >= 1.0 m/s,
|lateral drift| <= 0.5 m, no fall, 25 m.

Figures (in --out): fig2_rhythm.png (the paper's figure 2 from this run: the rhythm oscillator, from
a shadow of the controller that reproduces every bus target bit for bit, against the teaching
signal from the bus, and the error/frequency/K over time), fig3_joints.png (teacher against the
CPG's servo targets per joint during the walk, from the bus log), handover.png (per joint, targets
on the bus around the handover), fig5_strip.png (snapshots of the walk), path.png (torso from
above), reflex.png (the heading reflex: its estimate against the true heading, the hip yaw-pitch
targets, the lateral offset; when the teacher walks with one), acceptance_paths.png (with --starts). The last line of output is the summary line:
`walked <D> m in <T> s (<V> m/s), lateral drift <L> m, falls <N>`.

An earlier run's outputs in the same --out are moved into <out>/previous/ first (hil/outputs.py).

Exit status: 0 done (`acceptance`: and every start passed; `demo` reports the verdicts but does not
fail on them), 1 a run failed (or, for `acceptance`, a start failed), 2 bad usage or input, 3 the
controller did not reach free running within --learn-s, 130 / 143 / 129 interrupted by SIGINT /
SIGTERM / SIGHUP (as `hil run`: the interrupted run's outputs are complete).
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

from hil import outputs, signals
from hil.demo_acceptance import acceptance_stage
from hil.demo_clock import StageClock
from hil.demo_learn import Stored, learn_stage, stored_parameters
from hil.demo_options import DemoError, DemoOptions, _say, default_teacher, world_options
from hil.demo_teacher import _teacher, cpg_teacher, teacher_loop, teacher_reflex
from hil.demo_walk import walk_stage
from hil.run import RunConfig
from sim.base import atomic
from teachers.teacher_file import check_ticks
from teachers.walk_eval import loop_record

# hil.demo is the demo's API (tests, benchmarks); the command line is hil/demo_cli.py
__all__ = ["DemoError", "DemoOptions", "default_teacher", "run_demo"]

# what each part of the demo writes into --out (`acceptance` alone reads learn/nv and learned.json):
# an earlier run's are moved into <out>/previous/ first (hil/outputs.py), never mixed with a new run's
LEARN_OUTPUTS = ("learn", "learned.json", "teacher_cpg.csv", "fig2_rhythm.png", "handover.png")
WALK_OUTPUTS = ("walk", "demo.json", "fig3_joints.png", "fig5_strip.png", "path.png", "reflex.png")
ACCEPTANCE_OUTPUTS = ("start*", "acceptance.json", "acceptance_paths.png")


def prepare(o: DemoOptions, do_learn: bool, do_walk: bool) -> tuple[DemoOptions, Any, list[str], dict[str, Any]]:
    """Before the stages: the teacher read and checked, the earlier run's outputs set aside, the
    teacher as taught (the posture's constant columns) and its servo loop and reflex into the
    options. Returns (the options, the teacher as taught, its held joints, the report so far)."""
    src = _teacher(o.teacher)   # its metadata are checked as it is read (teachers/metadata.py)
    check_ticks(src, RunConfig.tick_s)   # before anything is written: the controller's tick
    o.out.mkdir(parents=True, exist_ok=True)
    moved = outputs.set_aside(o.out, (LEARN_OUTPUTS if do_learn else ()) + (WALK_OUTPUTS if do_walk else ())
                              + ACCEPTANCE_OUTPUTS)
    if moved:
        _say(f"demo: the earlier run's outputs in {o.out} moved to {o.out / outputs.PREVIOUS}/")
    tch, taught, held = cpg_teacher(src, o.out) if o.hold_posture else (src, Path(o.teacher), [])
    o = dataclasses.replace(o, teacher=taught, loop=o.loop if o.loop is not None else teacher_loop(src),
                            heading_reflex=teacher_reflex(src) if o.reflex else None)
    try:
        servo = loop_record(world_options(o).to_dict())
    except ValueError as e:
        raise DemoError(f"demo: {e}", 2) from None
    joints = tuple(tch.joints)
    report: dict[str, Any] = {"teacher": str(src.path), "taught": str(taught), "period_s": tch.period,
                              "joints": list(joints), "held_by_cpg": held, "learn_on": o.learn_on,
                              "servo_loop": servo,
                              "heading_reflex": o.heading_reflex.to_json() if o.heading_reflex is not None else None}
    _say(f"demo: teacher {src.path} ({tch.period:.4f} s period, {1 / tch.period:.2f} Hz), CPG joints "
         f"{' '.join(j for j in joints if j not in held)}"
         + (f"; posture held through the CPG (constant columns, {taught}): "
            + ", ".join(f"{j} {tch.column(j)[0]:+.3f} rad" for j in held) if held else ""))
    _say(f"demo: simulator servo loop {servo['agent_loop']}, gain {servo['servo_kp']:g} 1/s"
         + (", prediction" if servo["agent_loop"] == "server" and servo["servo_predict"] else "")
         + (" (the teacher's)" if o.servo_kp is None else ""))
    if o.heading_reflex is not None:
        _say(f"demo: walks with the firmware's heading reflex (gyro yaw -> hip yaw-pitch toe-out; gain, gain_i, u_max "
             f"{o.heading_reflex.option()}, the teacher's): the one sensory feedback, on posture joints, not the CPG")
    return o, tch, held, report


def write_report(o: DemoOptions, report: dict[str, Any], do_learn: bool, do_walk: bool) -> None:
    """After the stages: demo.json (acceptance.json when only the acceptance walks ran)."""
    name = "demo.json" if (do_learn or do_walk) else "acceptance.json"   # acceptance alone keeps demo.json
    with signals.deferred():
        atomic.write_text(o.out / name, json.dumps(report, indent=2, default=str) + "\n")
    _say(f"demo: wrote {o.out}/{name} and the figures in {o.out}")


def run_demo(o: DemoOptions, do_learn: bool = True, do_walk: bool = True,
             acceptance_fails: bool = False) -> tuple[int, dict[str, Any]]:
    """The demo; returns (exit status, the report of demo.json). A failed acceptance start makes
    the status 1 only with acceptance_fails (python -m hil acceptance); the demo reports it.
    The stage times are printed at the end, also of a demo that fails."""
    clock = StageClock()
    try:
        o, tch, held, report = prepare(o, do_learn, do_walk)
        stored: Stored = learn_stage(o, tch, held, report, clock) if do_learn else stored_parameters(o)
        main_walk = walk_stage(o, tch, held, stored, report, clock) if do_walk else None
        rc = acceptance_stage(o, tch, stored, report, do_walk, acceptance_fails, clock) if o.starts > 0 else 0
        clock.mark("prepare")
        report["stage_wall_s"] = clock.stages
        _say("demo: stage times (wall): " + clock.line())
        clock.printed = True
    finally:
        if not clock.printed and clock.stages:
            _say("demo: stage times so far (wall): " + clock.line())
    write_report(o, report, do_learn, do_walk)
    if main_walk is not None:
        print(main_walk.line(), flush=True)
    return rc, report
