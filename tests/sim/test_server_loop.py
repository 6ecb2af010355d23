"""The server's agent loop in our simulator (WorldOptions(agent_loop="server"), the default) and the
server side alone ("external"): latency, what the agent perceives, how a command is realised.

Independent expectations: the reference's protocol facts (a command answering the perception stamped
T first shows at T + 0.04; angles printed in degrees with 2 decimals; the accelerometer finite-
differences the torso velocity before the step; HingeEffector writes a float into dParamVel,
clamped, only strictly inside the range, and re-enables a body on a non-zero command), the ground
truth of the recording, and the servo law written out here."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim.agent_servo import AGENT_VMAX, LIMIT_MARGIN_RAD, VelocityServos, wire_velocity
from sim.options import WorldOptions
from sim.record import Recorder, Recording
from sim.world import World, quat_to_rot

QUANTUM = math.radians(0.01)


def _head_step(loop: str) -> tuple[np.ndarray, int]:
    """hj1 angles perceived after each step; the target steps from 0 to 1 rad before step `k`."""
    w = World(WorldOptions(agent_loop=loop, fixed_torso=True))
    w.reset(z=1.0)
    w.step(10)
    k = w.steps + 1
    out = [w.sensors().q[0]]
    w.set_targets({"hj1": 1.0})
    for _ in range(5):
        w.step(1)
        out.append(w.sensors().q[0])
    return np.array(out), k


def test_a_target_shows_in_the_perception_two_cycles_later_not_one() -> None:
    # perception i of the list is the one after step (k - 1 + i); the new target is answered in
    # step k (to the perception after step k - 1, stamped T) and first moves the joint in step k + 1
    q, _ = _head_step("server")
    assert abs(q[1] - q[0]) <= QUANTUM                      # T + 0.02: nothing yet
    moved = q[2] - q[1]                                     # T + 0.04: one step at the clamp
    assert moved == pytest.approx(AGENT_VMAX * 0.02, abs=2 * QUANTUM)
    # the in-step servo (no agent, no network) moves it in the very step the target is set
    q_in, _ = _head_step("in-step")
    assert q_in[1] - q_in[0] > 0.1


def test_the_perception_is_printed_as_the_server_prints_it() -> None:
    w = World()
    w.reset(settle_s=0.5)
    rec = Recorder()
    w.record(rec)
    rng = np.random.default_rng(4)
    for _ in range(40):
        w.set_targets(rng.uniform(-0.3, 0.3, size=22) * 0.5)
        w.step(1)
        s = w.sensors()
        deg = np.degrees(s.q) * 100
        assert np.abs(deg - np.round(deg)).max() < 1e-6                 # angles: 0.01 deg steps
        assert np.abs(s.q - w.joint_angles()).max() <= QUANTUM / 2 + 1e-12   # of the true angle
        g = np.degrees(s.gyro) * 100
        assert np.abs(g - np.round(g)).max() < 1e-6                     # gyro: 0.01 deg/s
        for v in (s.acc, s.foot_force.ravel(), s.foot_cop.ravel()):
            assert np.abs(v * 100 - np.round(v * 100)).max() < 1e-6      # 2 decimals
        a = w.answer * 1e6
        assert np.abs(a - np.round(a)).max() < 1e-6                     # the agent writes 6 decimals
    r = Recording(rec.frames(), rec.meta)
    # dq is what the bridge reports: the difference of successive printed angles over the cycle
    q = r.field("q")
    np.testing.assert_allclose(r.field("dq")[1:], np.diff(q, axis=0) / 0.02, atol=1e-9)


def test_the_accelerometer_has_the_servers_timing() -> None:
    """SimSpark computes ACC before the step from the two previous torso velocities, so the
    perception after step k carries R_{k-1}^T ((v_{k-1} - v_{k-2}) / dt - g)."""
    w = World()
    w.reset()
    rec = Recorder()
    w.record(rec)
    w.set_targets({"rlj3": 0.4, "llj3": -0.2, "rlj4": -0.5})
    w.step(30)
    r = Recording(rec.frames(), rec.meta)
    v, quat, acc = r.field("torso_vel"), r.field("torso_quat"), r.field("acc")
    for k in range(2, 30):
        R = quat_to_rot(quat[k - 1])
        expect = R.T @ ((v[k - 1] - v[k - 2]) / 0.02 - np.array([0.0, 0.0, -9.81]))
        np.testing.assert_allclose(acc[k], expect, atol=0.005 + 1e-9)   # printed to 2 decimals
    assert np.abs(acc[2:] - acc[1:-1]).max() > 0.5                      # a moving robot, not rest


def _external(**kw: object) -> World:
    w = World(WorldOptions(agent_loop="external", fixed_torso=True, **kw))  # type: ignore[arg-type]
    w.reset(z=1.0)
    return w


def test_a_command_is_realised_as_a_float_clamped_to_the_joints_speed() -> None:
    w = _external()
    i = w.model.joint_index("hj2")
    w.set_velocities({"hj1": 0.1, "hj2": -100.0})
    w.step(1)
    cmd = w.sensors().cmd
    assert cmd[0] == float(np.float32(0.1)) != 0.1
    assert cmd[i] == float(-np.float32(w.model.joints[i].max_speed))
    w.step(3)                                                    # kept until changed
    assert w.sensors().cmd[0] == float(np.float32(0.1))
    with pytest.raises(ValueError, match="set_velocities"):
        World().set_velocities({"hj1": 1.0})


@pytest.mark.parametrize("quirk", [True, False])
def test_a_command_is_ignored_while_the_joint_is_at_its_stop(quirk: bool) -> None:
    """Driven into its stop, the head stays pinned when told to come back: the server keeps the old
    velocity (the 2019 'exploding toes' fix); without the quirk it comes back."""
    w = _external(limit_quirk=quirk)
    w.set_velocities({"hj1": -6.0})
    w.step(50)                                                   # -120 deg is reached in ~0.35 s
    lo = w.model.joints[0].lower
    assert w.joint_angles()[0] <= lo + 1e-3
    w.set_velocities({"hj1": 2.0})
    w.step(20)
    if quirk:
        assert w.joint_angles()[0] <= lo + 1e-3 and w.sensors().cmd[0] == float(np.float32(-6.0))
    else:
        assert w.joint_angles()[0] > lo + 0.5


def test_a_nonzero_command_wakes_an_auto_disabled_body() -> None:
    w = World(WorldOptions(agent_loop="external"))
    w.reset()
    lib, s = w.lib, w._s
    w.push([60.0, 0.0, 0.0], 0.2)                    # the robot falls and comes to rest, motors at 0:
    w.step(200)                                      # ODE disables every body
    assert w.fallen and not any(lib.dBodyIsEnabled(s.body[i]) for i in range(s.n_bodies))
    w.set_velocities({"hj1": 0.0})                   # a zero command wakes nothing
    w.step(1)
    assert not any(lib.dBodyIsEnabled(s.body[i]) for i in range(s.n_bodies))
    w.set_velocities({"hj1": 1.0})                   # a non-zero one wakes the joint's child (the neck)
    w.step(1)
    assert lib.dBodyIsEnabled(s.body[w.body_names.index("neck")])
    w.step(5)
    assert w.joint_angles()[0] > 0.05                # and the head turns


def test_settling_keeps_the_loops_pipeline() -> None:
    """reset(settle_s) restarts the clock and nothing else: the answer in flight and the held
    perception carry over, so a settled run continues exactly as one that never stopped."""
    t = np.zeros(22)
    t[12] = 0.3
    a = World()
    a.reset(settle_s=0.5, targets=t)
    a.step(20)
    b = World()
    b.reset(targets=t)
    b.step(45)
    assert a.time == pytest.approx(0.4) and b.time == pytest.approx(0.9)
    assert list(a.sensors().torso_pos) == list(b.sensors().torso_pos)
    assert list(a.answer) == list(b.answer)


def test_the_servo_law_is_the_one_written_here() -> None:
    """sim/csrc/agent_servo.c (through VelocityServos) against the law in its documentation."""
    rng = np.random.default_rng(7)
    for predict in (True, False):
        sv = VelocityServos(kp=30.0, predict=predict)
        lim = {j.name: (j.lower, j.upper) for j in World().model.joints}
        last = {n: 0.0 for n in sv.joints}
        for _ in range(50):
            q = {n: float(rng.uniform(*lim[n])) for n in sv.joints}
            tgt: dict[str, float | None] = {n: float(rng.uniform(-3, 3)) for n in sv.joints}
            tgt["hj2"] = None                                    # no target: stopped
            out = sv.command(q, tgt)
            for j in World().model.joints:
                n = j.name
                if tgt[n] is None:
                    expect = 0.0
                else:
                    r = min(max(tgt[n], j.lower + LIMIT_MARGIN_RAD), j.upper - LIMIT_MARGIN_RAD)
                    qe = q[n] + 0.02 * last[n] if predict else q[n]
                    expect = min(max(30.0 * (r - qe), -AGENT_VMAX), AGENT_VMAX)
                assert out[j.effector] == pytest.approx(expect, abs=1e-12), n
                last[n] = expect
    assert wire_velocity(0.1234564) == 0.123456 and wire_velocity(-1.0000005e-7) == 0.0
    with pytest.raises(ValueError, match="kp"):
        VelocityServos(kp=60.0)
