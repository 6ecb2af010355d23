"""The in-step servo (WorldOptions(agent_loop="in-step"): a P loop inside the physics step on the
exact angle) on a robot held by the torso (WorldOptions.fixed_torso): speed limit, settling, stops.
The server loop's servo has its own tests (test_server_loop.py)."""
from __future__ import annotations

import numpy as np
import pytest

from sim.options import WorldOptions
from sim.record import Recorder, Recording
from sim.world import World


def _run(opts: WorldOptions, phases: list[tuple[np.ndarray, int]]) -> tuple[World, Recording]:
    w = World(opts)
    w.reset(z=1.0)
    rec = Recorder()
    w.record(rec)
    for targets, steps in phases:
        w.set_targets(targets)
        w.step(steps)
    assert rec.meta is not None
    return w, Recording(rec.frames(), rec.meta)


def _limits(w: World) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    m = w.model
    return (np.array([j.lower for j in m.joints]), np.array([j.upper for j in m.joints]),
            np.array([j.max_speed for j in m.joints]))


@pytest.fixture(scope="module")
def step_run() -> tuple[World, Recording, np.ndarray]:
    w = World(WorldOptions(agent_loop="in-step", fixed_torso=True))
    lo, hi, _ = _limits(w)
    # the larger side of each joint's range, 80 % of the way: every step is > 0.6 rad
    target = np.where(hi > -lo, 0.8 * hi, 0.8 * lo)
    w, r = _run(WorldOptions(agent_loop="in-step", fixed_torso=True), [(target, 150)])
    return w, r, target


def test_servo_speed_never_exceeds_the_joint_limit(step_run: tuple[World, Recording, np.ndarray]) -> None:
    w, r, target = step_run
    _, _, vmax = _limits(w)
    q = np.vstack([np.zeros(w.n_joints), r.field("q")])
    per_step = np.abs(np.diff(q, axis=0)) / w.options.dt
    dq = np.abs(r.field("dq"))
    for i, name in enumerate(w.joint_names):
        assert per_step[:, i].max() <= vmax[i] * (1 + 1e-3), name
        # the instantaneous rate of a joint inside a moving chain may exceed the motor's target by
        # the solver's slack; bounded at 0.5 %
        assert dq[:, i].max() <= vmax[i] * 1.005, name
        # and the clamp is what limits it (a step this large saturates the P loop)
        assert per_step[:, i].max() >= 0.95 * vmax[i], name


def test_servo_settles_on_the_target(step_run: tuple[World, Recording, np.ndarray]) -> None:
    w, r, target = step_run
    t = r.field("time")
    q = r.field("q")
    settled = q[t >= 2.0]
    np.testing.assert_allclose(settled, np.broadcast_to(target, settled.shape), atol=1e-3)
    # and no overshoot on the way (P loop into a velocity motor, kp·dt = 0.5)
    over = (q - target) * np.sign(target)
    assert over.max() < 1e-3


def test_joint_limits_hold_when_targets_lie_beyond_them() -> None:
    w = World(WorldOptions(agent_loop="in-step", fixed_torso=True))
    lo, hi, _ = _limits(w)
    beyond = np.where(hi > -lo, hi + 0.5, lo - 0.5)
    w, r = _run(WorldOptions(agent_loop="in-step", fixed_torso=True), [(beyond, 150), (np.zeros(22), 150)])
    q = r.field("q")
    pushing = q[:150]                  # targets beyond the stops: held within 1 mrad of them
    assert np.all(pushing >= lo - 1e-3) and np.all(pushing <= hi + 1e-3)
    limit = np.where(beyond > 0, hi, lo)
    np.testing.assert_allclose(q[100:150], np.broadcast_to(limit, (50, 22)), atol=2e-3)
    # coming back at full speed, a stop near the target (raj2/raj4/laj2/laj4 stop at ±1°) may be
    # passed by at most one step of travel before it acts (ODE tests stops at the start of a step)
    slack = w.options.dt * np.array([j.max_speed for j in w.model.joints])
    assert np.all(q >= lo - slack) and np.all(q <= hi + slack)
    # the limit quirk must not lock a joint at its stop: back to 0 once the target is inside
    np.testing.assert_allclose(q[-1], 0.0, atol=1e-3)


def test_unclamped_targets_overshoot_a_stop_by_at_most_one_step_of_travel() -> None:
    """Raw SimSpark behaviour (an agent sending beyond-range targets): ODE checks a stop at the
    start of a step, so the joint can pass it by vmax·dt before the stop pushes it back."""
    opts = WorldOptions(agent_loop="in-step", fixed_torso=True, clamp_targets=False)
    w = World(opts)
    lo, hi, vmax = _limits(w)
    beyond = np.where(hi > -lo, hi + 0.5, lo - 0.5)
    w, r = _run(opts, [(beyond, 150), (np.zeros(22), 150)])
    q = r.field("q")[:150]
    slack = vmax * opts.dt * 1.01
    assert np.all(q >= lo - slack) and np.all(q <= hi + slack)
    assert np.abs(r.field("q")[-1]).max() < 1e-3


def test_effort_reports_the_holding_torque() -> None:
    """Hip pitch of a leg held 80° forward carries the leg's weight: effort ≈ m g r (statics)."""
    opts = WorldOptions(agent_loop="in-step", fixed_torso=True)
    w, r = _run(opts, [({"rlj3": np.radians(80.0)}, 100)])  # type: ignore[list-item]
    i = w.model.joint_index("rlj3")
    names = w.body_names
    bp = r.field("body_pos")[-1]
    masses = {b.name: b.mass for b in w.model.bodies}
    leg = ["rthigh", "rshank", "rankle", "rfoot"]
    h = w.hinge("rlj3")
    # gravity's torque about the hinge axis on everything below it; the joint must cancel it
    gravity = sum(np.cross(bp[names.index(b)] - h["anchor"], [0, 0, -9.81 * masses[b]]) for b in leg)
    tau_g = float(np.dot(gravity, h["axis"]))
    assert abs(tau_g) > 0.3                       # a real load (leg 0.825 kg, arm ~ 0.1 m)
    assert r.field("effort")[-1, i] == pytest.approx(-tau_g, rel=0.02)


def test_limit_quirk_ignores_commands_at_a_stop() -> None:
    """SimSpark writes no new velocity while a joint is not strictly inside its range. A servo
    converging onto the stop itself (margin 0) therefore stays there when the target moves back;
    without the quirk it follows."""
    held = {}
    for quirk in (True, False):
        opts = WorldOptions(agent_loop="in-step", fixed_torso=True, target_margin=0.0, limit_quirk=quirk)
        w, r = _run(opts, [({"hj1": -3.0}, 150), ({"hj1": 0.0}, 100)])  # type: ignore[list-item]
        held[quirk] = r.field("q")[-1, w.model.joint_index("hj1")]
    assert held[True] == pytest.approx(np.radians(-120.0), abs=1e-6)
    assert held[False] == pytest.approx(0.0, abs=1e-3)
