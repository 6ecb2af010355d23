"""The command lines `python -m hil demo` and `python -m hil acceptance` (hil/demo.py): their
options, checked, into DemoOptions, and the exit status of each error."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hil import exits, signals
from hil.demo import run_demo
from hil.demo_options import (GOAL_M, MAX_DRIFT_M, MIN_SPEED, SERVER_MAX_DRIFT_M, SERVER_MIN_SPEED, DemoError,
                              DemoOptions, default_teacher)
from hil.server_opts import add_server_arguments, run_fields
from sim.base.paths import REPO_ROOT
from teachers import walk_eval
from teachers.metadata import SERVO_KP_MAX


def add_arguments(ap: argparse.ArgumentParser, acceptance: bool = False) -> None:
    ap.add_argument("--teacher", type=Path, default=None,
                    help=f"teacher CSV (default the committed teacher, {default_teacher().relative_to(REPO_ROOT)})")
    ap.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder (default out/demo)")
    if acceptance:
        ap.add_argument("--nv-dir", type=Path, help="stored parameters (default <out>/learn/nv, from python -m hil demo)")
    else:
        ap.add_argument("--learn-on", choices=("stand", "ground"), default="stand",
                        help="stand (default): the robot hangs on a test stand while it learns (hil/gantry.py); "
                             "ground: the teacher walks the robot open-loop while the controller learns")
        ap.add_argument("--learn-s", type=float, default=150.0,
                        help="limit for the controller to reach free running, simulated s (default 150)")
        ap.add_argument("--after", type=float, default=3.0, help="keep running this long after F = 0, s (default 3)")
        ap.add_argument("--start-phase", type=float, default=0.0,
                        help="store the learned state when the CPG is at this phase of the teacher (0..1), so the "
                             "walk starts from that posture (default 0: the teacher's first sample, where the "
                             "teacher itself starts; some mid-stride postures do not even stand)")
    ap.add_argument("--starts", type=int, default=5 if acceptance else 0,
                    help=f"acceptance walks from this many start conditions (default {5 if acceptance else 0})")
    seed = int(getattr(walk_eval, "HELD_OUT_SEED", 0))
    ap.add_argument("--seed", type=int, default=seed,
                    help=f"seed of the start conditions (default {seed}: teachers.walk_eval's held-out conditions, "
                         "those of the teacher files' open-loop figures)")
    ap.add_argument("--servo-kp", type=float, default=None,
                    help="simulator servo gain, 1/s (default: the teacher's open_loop.servo_kp, else the simulator's)")
    ap.add_argument("--agent-loop", choices=("server", "in-step"), default=None,
                    help="the simulator's servo loop (default: the teacher's; the server's agent loop for a teacher "
                         "tuned in it, the in-step servo for one measured before it existed)")
    ap.add_argument("--no-reflex", action="store_true",
                    help="walk without the firmware's heading reflex even if the teacher names one (open loop)")
    ap.add_argument("--no-open-loop", action="store_true",
                    help="acceptance: do not also play the teacher open loop from each start for comparison")
    ap.add_argument("--no-hold-posture", action="store_true",
                    help="do not teach the teacher's posture metadata as constant columns (the other joints then "
                         "hold the firmware's home posture, 0)")
    ap.add_argument("--hard-start", action="store_true",
                    help="walks start with the loaded CPG at once, from standing in its first posture (default: "
                         "soft start, the teacher blends the robot into the gait and hands over to the CPG)")
    ap.add_argument("--walk-m", type=float, default=GOAL_M, help=f"walk this far, m (default {GOAL_M:g})")
    ap.add_argument("--walk-s", type=float, default=60.0, help="time limit of a walk, simulated s (default 60)")
    ap.add_argument("--settle", type=float, default=1.0, help="settle time before each run, s (default 1)")
    ap.add_argument("--bus", default="auto", help="auto (default), udp, or a SocketCAN interface")
    ap.add_argument("--port", type=int, default=43113, help="UDP port of the host-local bus (default 43113)")
    ap.add_argument("--gif", action="store_true", help="also write walk/run.gif")
    ap.add_argument("--no-progress", action="store_true", help="no progress bars")
    ap.add_argument("--peer-timeout", type=float, default=1.0,
                    help="a run ends with an error when the controller or the simulator is silent this long, s "
                         "(default 1; more on a loaded machine)")
    ap.add_argument("--min-speed", type=float, default=None,
                    help=f"acceptance: slowest passing average speed, m/s (default {MIN_SPEED:g}; --sim simspark "
                         f"{SERVER_MIN_SPEED:g}, issue 12's)")
    ap.add_argument("--max-drift", type=float, default=None,
                    help=f"acceptance: largest passing |lateral drift|, m (default {MAX_DRIFT_M:g}; --sim simspark "
                         f"{SERVER_MAX_DRIFT_M:g})")
    add_server_arguments(ap, connection=True)


def main(args: argparse.Namespace, acceptance: bool = False) -> int:
    teacher = args.teacher or default_teacher()
    if not (args.walk_m > 0 and 0 < args.walk_s <= 3600 and args.starts >= 0 and args.settle >= 0):
        print("hil demo: error: --walk-m > 0, --walk-s in (0, 3600], --starts >= 0, --settle >= 0", file=sys.stderr)
        return 2
    if not acceptance and not (0 < args.learn_s <= 3600 and 0 <= args.after <= 60 and 0 <= args.start_phase < 1):
        print("hil demo: error: --learn-s in (0, 3600], --after in [0, 60], --start-phase in [0, 1)", file=sys.stderr)
        return 2
    if args.servo_kp is not None and not 0 < args.servo_kp < SERVO_KP_MAX:
        print(f"hil demo: error: --servo-kp must be in (0, {SERVO_KP_MAX:g}) 1/s (kp dt < 2 at the 20 ms step), "
              f"got {args.servo_kp:g}", file=sys.stderr)
        return 2
    o = DemoOptions(teacher=teacher, out=args.out, starts=args.starts, seed=args.seed, walk_m=args.walk_m,
                    walk_s=args.walk_s, settle_s=args.settle, bus=args.bus, port=args.port, gif=args.gif,
                    progress=not args.no_progress, hold_posture=not args.no_hold_posture,
                    soft_start=not args.hard_start, servo_kp=args.servo_kp,
                    loop=None if args.agent_loop is None else {"agent_loop": args.agent_loop},
                    # the open-loop comparison runs in our simulator: not what a walk on the server is compared with
                    compare_open_loop=not args.no_open_loop and args.sim == "ode",
                    reflex=not args.no_reflex, sim=args.sim, min_speed=args.min_speed, max_drift=args.max_drift,
                    peer_timeout_s=args.peer_timeout)
    if not 0 < o.peer_timeout_s <= 600:
        print("hil demo: error: --peer-timeout must be in (0, 600] s", file=sys.stderr)
        return 2
    if args.sim == "simspark":
        o.server = {k: v for k, v in run_fields(args).items() if k != "sim"}
    if acceptance:
        o.nv_dir = args.nv_dir
    else:
        o.learn_on, o.learn_s, o.after_s, o.start_phase = args.learn_on, args.learn_s, args.after, args.start_phase
    try:
        with signals.armed():   # between the runs too (plots, comparisons); the runs defer their clean-up
            rc, _ = run_demo(o, do_learn=not acceptance, do_walk=not acceptance, acceptance_fails=acceptance)
    except KeyboardInterrupt as e:   # Ctrl-C, SIGTERM, SIGHUP (hil/signals.py)
        signum = signals.signum_of(e)
        print(f"hil demo: interrupted by {signals.signal_name(signum)}; the runs so far left their outputs in "
              f"{o.out} (an interrupted run: firmware.log, bus.log.failed, summary.json); no {'acceptance' if acceptance else 'demo'}.json",
              file=sys.stderr)
        return signals.exit_status(signum)
    except DemoError as e:   # a stage that ran and failed (1), or refused its input (2)
        print(f"hil demo: error: {e}", file=sys.stderr)
        return e.code
    except exits.setup_errors() as e:   # the teacher file, the firmware, the bus: hil/exits.py's rule
        return exits.refuse("hil demo", e)
    return rc

