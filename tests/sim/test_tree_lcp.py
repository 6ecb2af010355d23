"""The tree-structured LCP solver of the project's ODE build (sim/ode/step_tree.h) against ODE's own
dense Dantzig solver on the very same problems (WorldOptions.lcp="check" runs both on every step
and keeps the largest difference of the constraint forces): a walk, standing on both feet (8
contact points), lying after a fall, held on a stand (a fixed joint to the environment), the in-step
servo. A loop of joints goes to ODE's solver, and so does every island in the fallback test mode,
which exercises the A the fallback builds."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sim.options import WorldOptions
from sim.record import Recorder
from sim.trajectory import read_trajectory
from sim.world import World
from tests.bench.bench_sim import gait_targets

REPO = Path(__file__).resolve().parents[2]
# Both solve A lambda = rhs + w exactly; what differs is rounding, amplified by A's condition
# (cfm 1e-8 / 0.02 s on the motor and stop rows against J M^-1 J' entries of 10..1000): measured
# 1.2e-9 of the largest force on a walk, so 1e-7 leaves room and still catches any wrong row.
REL_TOL = 1e-7


def _available() -> bool:
    from sim._build import load
    return bool(load()[1].sim_lcp_available())


pytestmark = pytest.mark.skipif(not _available(), reason="the project's ODE build is not there (bash sim/ode/build_ode.sh)")


def _walk(w: World, seconds: float) -> np.ndarray:
    tr = read_trajectory(REPO / "teachers" / "walk6.csv", w.joint_names)
    n = int(round(seconds / w.options.dt))
    t = (np.arange(n) + 1) * w.options.dt
    return tr.targets(w.joint_names, t, loop=True) * np.clip(t / 0.5, 0, 1)[:, None]


def _checked(w: World, steps: int) -> dict[str, float]:
    st = w.lcp_stats()
    assert st["fallbacks"] == 0 and st["dantzig"] == 0, st
    assert st["checks"] == st["tree"] == steps, st     # one island a step, every one compared
    assert st["max_rel_diff"] < REL_TOL, st
    return st


def test_walk_every_step_agrees_with_dantzig() -> None:
    w = World(WorldOptions(lcp="check"))
    w.reset()
    targets = _walk(w, 10.0)
    assert w.step(len(targets), targets=targets) == len(targets)
    assert not w.fallen
    st = _checked(w, len(targets))
    assert st["max_abs_diff"] < 1e-4, st   # N (or N m): against forces of order 10 N


def test_double_support_agrees_with_dantzig() -> None:
    # a squat on both feet (the bench's gait): the largest LCP, 22 x 6 + 8 x 3 rows. (Standing still
    # at targets 0 the server loop's answers become exactly 0 and the island is soon auto-disabled.)
    w = World(WorldOptions(lcp="check"))
    w.reset()
    targets = gait_targets(w, 100)
    contacts = []
    for k in range(100):
        w.step(1, targets=targets[k:k + 1])
        contacts.append(int(w.sensors().foot_contacts.sum()))
    assert contacts.count(8) > 50, contacts
    _checked(w, 100)


def test_lying_after_a_fall_agrees_with_dantzig() -> None:
    w = World(WorldOptions(lcp="check"))
    w.reset()
    w.push([40.0, 0.0, 0.0], seconds=0.2)
    w.step(150)
    assert w.fallen
    st = w.lcp_stats()
    # lying still, the island may be disabled (no LCP then); while it moves, every step is checked
    assert st["checks"] == st["tree"] > 50 and st["fallbacks"] == 0 and st["dantzig"] == 0, st
    assert st["max_rel_diff"] < REL_TOL, st


def test_on_a_stand_and_in_step_servo_agree_with_dantzig() -> None:
    for opts in (WorldOptions(lcp="check", fixed_torso=True), WorldOptions(lcp="check", agent_loop="in-step")):
        w = World(opts)
        w.reset()
        w.step(100, targets=gait_targets(w, 100))
        _checked(w, 100)


def test_a_loop_of_joints_goes_to_odes_solver() -> None:
    w = World(WorldOptions(lcp="tree"))
    w.reset()
    lib, ffi, s = w.lib, w.ffi, w._s
    rf, lf = (s.body[w.model.body_index(n)] for n in ("rfoot", "lfoot"))
    h = lib.dJointCreateHinge(s.world, ffi.NULL)    # right foot to left foot: a loop through the legs
    lib.dJointAttach(h, rf, lf)
    p, q = lib.dBodyGetPosition(rf), lib.dBodyGetPosition(lf)
    lib.dJointSetHingeAnchor(h, (p[0] + q[0]) / 2, (p[1] + q[1]) / 2, (p[2] + q[2]) / 2)
    lib.dJointSetHingeAxis(h, 1.0, 0.0, 0.0)
    w.step(10)
    st = w.lcp_stats()
    assert st["tree"] == 0 and st["dantzig"] == 10, st


def _path(w: World, targets: np.ndarray, mode: int | None = None) -> np.ndarray:
    w.reset()
    if mode is not None:    # a solver mode the options do not offer, set on the world reset() built
        assert w.lib.sim_lcp_set(w._s.world, mode) == 0
    rec = Recorder()
    w.record(rec)
    w.step(len(targets), targets=targets)
    w.record(None)
    off = w.layout["torso_pos"][0]
    return rec.frames()[:, off:off + 3]


def test_fallback_builds_the_same_A_as_the_stepper() -> None:
    ref = World(WorldOptions(lcp="dantzig"))
    targets = _walk(ref, 1.0)
    a = _path(ref, targets)
    w = World(WorldOptions(lcp="tree"))
    b = _path(w, targets, mode=w.lib.SIM_LCP_REFUSE)
    st = w.lcp_stats()
    assert st["fallbacks"] == len(targets) and st["tree"] == 0, st
    # the same LCP through ODE's solver, A summed in another order: rounding only, and over 1 s of
    # walking that stays far below a micrometre
    assert np.abs(a - b).max() < 1e-9, np.abs(a - b).max()


def test_check_needs_the_project_build_and_tree_is_the_default() -> None:
    assert WorldOptions().lcp == "tree"
    assert World().lcp == "tree"
    with pytest.raises(ValueError, match="lcp"):
        WorldOptions(lcp="quick")
