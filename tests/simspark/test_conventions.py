"""The same joint semantics on both simulators: names, order, axes, anchors, limits, servo law.

The bridge's joint table (sim/simspark/joints.py, typed from the reference README) is compared with
the model our ODE simulator loads (sim/nao_type0.json, generated from the reference JSON by another
tool): if they agree, a target of q rad on joint j means the same motion in both, with no sign flip
or offset, and a teacher tuned on one plays on the other.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim.model import load_model
from sim.options import WorldOptions
from sim.simspark.joints import BY_PERCEPTOR, JOINT_NAMES, MAX_SPEED_RAD_S, effector_to_perceptor, perceptor_to_effector
from sim.simspark.servo import DEFAULT_KP, VelocityServos

MODEL = load_model()


def test_same_joint_names_and_order() -> None:
    assert MODEL.joint_names == JOINT_NAMES


@pytest.mark.parametrize("name", JOINT_NAMES)
def test_same_axis_anchor_limits_and_effector(name: str) -> None:
    ours = MODEL.joints[MODEL.joint_index(name)]
    server = BY_PERCEPTOR[name]
    assert ours.effector == server.effector == perceptor_to_effector(name)
    assert effector_to_perceptor(server.effector) == name
    # same direction (ODE normalises the axis; a flipped axis would be a sign change)
    a, b = np.asarray(ours.axis, float), np.asarray(server.axis, float)
    assert np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b)) == pytest.approx(1.0, abs=1e-9)
    assert ours.anchor == pytest.approx(server.anchor, abs=1e-12)
    assert (ours.lower, ours.upper) == pytest.approx((server.lower, server.upper), abs=1e-9)
    assert (ours.parent, ours.child) == (server.parent, server.child)
    assert ours.max_speed == pytest.approx(MAX_SPEED_RAD_S, abs=1e-4)


def test_effector_names_follow_the_rule() -> None:
    for p in JOINT_NAMES:
        e = perceptor_to_effector(p)
        assert e == p.replace("j", "e", 1) and e != p
    assert perceptor_to_effector("rlj7") == "rle7"
    with pytest.raises(KeyError, match="unknown joint perceptor 'rle3'"):
        perceptor_to_effector("rle3")


def test_servo_gain_is_our_simulators() -> None:
    assert DEFAULT_KP == WorldOptions().servo_kp


def _plant(q: float, v: float, dt: float) -> float:
    return q + v * dt


def test_predicted_servo_on_the_delayed_plant_equals_our_simulators_servo_one_cycle_later() -> None:
    """Our simulator: q[k+1] = q[k] + dt clamp(kp (r[k] - q[k])). The server: the command answering
    message k moves the joint between messages k+1 and k+2."""
    kp, dt, vmax = DEFAULT_KP, 0.02, MAX_SPEED_RAD_S
    r = [0.0] * 5 + [0.8] * 40 + [0.1 * math.sin(0.3 * k) for k in range(60)]
    ours = [0.0]
    for k in range(len(r) - 1):
        ours.append(ours[-1] + dt * max(-vmax, min(vmax, kp * (r[k] - ours[-1]))))
    for predict in (True, False):
        servo = VelocityServos(["rlj3"], kp=kp, predict=predict, limit_margin=0.0)
        q = [0.0, 0.0]
        for k in range(len(r)):
            v_cmd = servo.command({"rlj3": q[k]}, {"rlj3": r[k]})["rle3"]
            q.append(_plant(q[k + 1], v_cmd, dt))   # realised one cycle late
        err = max(abs(a - b) for a, b in zip(ours, q[1:len(ours) + 1]))
        overshoot = max(q[5:45]) - 0.8
        if predict:
            assert err < 1e-12                   # identical response, delayed by one cycle
            assert overshoot <= 1e-12
        else:
            assert err > 0.05 and overshoot > 0.05   # the plain P loop rings with the 2-cycle latency


def test_servo_clamps_velocity_and_targets() -> None:
    s = VelocityServos(["rlj4"])
    v = s.command({"rlj4": -1.0}, {"rlj4": 0.5})["rle4"]      # target above the 1 deg stop
    assert v == pytest.approx(MAX_SPEED_RAD_S)
    s.reset()
    v = s.command({"rlj4": 0.0}, {"rlj4": 0.5})["rle4"]
    assert v == pytest.approx(DEFAULT_KP * (math.radians(1 - 0.5) - 0.0))   # the target is 0.5 deg inside the stop
    s.reset()
    assert s.command({"rlj4": 0.0}, {})["rle4"] == 0.0           # no target: stop the joint
    with pytest.raises(ValueError, match="not finite"):
        s.command({"rlj4": 0.0}, {"rlj4": float("nan")})
    with pytest.raises(ValueError, match="kp\\*dt"):
        VelocityServos(kp=60.0)
