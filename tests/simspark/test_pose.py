"""Pose estimate: leg kinematics against closed forms and the README's sign facts; the attitude filter
and the leg odometry against synthetic motions whose truth is known."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim.simspark.joints import JOINT_NAMES
from sim.simspark.pose import FOOT_REST, PoseEstimator, leg_fk, rotation

ZERO = {n: 0.0 for n in JOINT_NAMES}
HIP = np.array([0.0, -0.01, -0.115])       # y, z of the hip pitch anchor (x = +-0.055)
KNEE = np.array([0.0, -0.005, -0.235])
ANKLE = np.array([0.0, -0.005, -0.335])


def test_rest_pose_puts_the_feet_at_their_rest_positions() -> None:
    for f in ("rf", "lf"):
        p, r = leg_fk(f, ZERO)
        assert p == pytest.approx(FOOT_REST[f]) and r == pytest.approx(np.eye(3))


@pytest.mark.parametrize("q3, q4, q5", [(0.5, 0.0, 0.0), (0.0, -1.0, 0.0), (0.3, -0.8, 0.4), (-0.2, -2.0, 1.2)])
def test_pitch_chain_matches_the_planar_closed_form(q3: float, q4: float, q5: float) -> None:
    for f, legs in (("rf", "rlj"), ("lf", "llj")):
        ang = dict(ZERO, **{f"{legs}3": q3, f"{legs}4": q4, f"{legs}5": q5})
        p, r = leg_fk(f, ang)
        # nested rotations: hip rotates everything below it, knee everything below the knee, ...
        def rot(v, a):  # noqa: ANN001, ANN202
            return np.array([v[0] * math.cos(a) - v[1] * math.sin(a), v[0] * math.sin(a) + v[1] * math.cos(a)])
        hip, knee, ankle, foot = HIP[1:], KNEE[1:], ANKLE[1:], np.array([0.025, -0.375])
        expect = hip + rot(knee - hip + rot(ankle - knee + rot(foot - ankle, q5), q4), q3)
        assert p[1:] == pytest.approx(expect, abs=1e-12)
        assert p[0] == pytest.approx(FOOT_REST[f][0])
        assert r == pytest.approx(rotation((1, 0, 0), q3 + q4 + q5))


def test_signs_are_those_the_reference_states() -> None:
    """README 'Surprising things' 4: +lj3 swings the leg forward, -lj4 bends the knee, +lj5 lifts the toes,
    yaw about +z is positive to the left, negative rlj2 / positive llj2 move the foot outward."""
    fwd = leg_fk("rf", dict(ZERO, rlj3=0.3))[0]
    assert fwd[1] > FOOT_REST["rf"][1] + 0.05                      # forward = +y
    bent = leg_fk("rf", dict(ZERO, rlj4=-0.6))[0]
    assert bent[1] < FOOT_REST["rf"][1] and bent[2] > FOOT_REST["rf"][2]  # foot goes back and up
    _, r = leg_fk("rf", dict(ZERO, rlj5=0.3))
    assert (r @ np.array([0.0, 1.0, 0.0]))[2] > 0.2                # the foot's forward axis tilts up
    out_r = leg_fk("rf", dict(ZERO, rlj2=-0.3))[0]
    out_l = leg_fk("lf", dict(ZERO, llj2=0.3))[0]
    assert out_r[0] > FOOT_REST["rf"][0] + 0.05 and out_l[0] < FOOT_REST["lf"][0] - 0.05  # right is +x
    # the hip yaw-pitch joints are not coupled: moving one leaves the other foot alone
    assert leg_fk("lf", dict(ZERO, rlj1=-0.5))[0] == pytest.approx(FOOT_REST["lf"])


def _imu(r_prev: np.ndarray, r: np.ndarray, dt: float, a_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gyro (body rates) and accelerometer (R^T (a - g)) of a torso turning from r_prev to r, quantised
    as the server prints them (0.01 deg/s, 0.01 m/s^2)."""
    d = r_prev.T @ r
    ang = math.acos(max(-1.0, min(1.0, (np.trace(d) - 1) / 2)))
    if ang < 1e-12:
        w = np.zeros(3)
    else:
        w = ang / (2 * math.sin(ang)) * np.array([d[2, 1] - d[1, 2], d[0, 2] - d[2, 0], d[1, 0] - d[0, 1]]) / dt
    gyro = np.round(np.degrees(w), 2)
    acc = np.round(r.T @ (a_world - np.array([0.0, 0.0, -9.81])), 2)
    return np.radians(gyro), acc


def test_attitude_follows_a_tumbling_torso() -> None:
    """Synthetic: roll/pitch up to 15 deg and a 90 deg turn in 10 s; gyro and acc quantised as printed."""
    est = PoseEstimator()
    dt = 0.02
    r_prev = None
    worst_tilt = worst_heading = 0.0
    for k in range(501):
        t = k * dt
        yaw = math.radians(90) * min(t / 8.0, 1.0)
        pitch = math.radians(15) * math.sin(2 * math.pi * 0.5 * t)
        roll = math.radians(8) * math.sin(2 * math.pi * 0.3 * t + 1)
        r = rotation((0, 0, 1), yaw) @ rotation((1, 0, 0), pitch) @ rotation((0, 1, 0), roll)
        gyro, acc = _imu(r if r_prev is None else r_prev, r, dt, np.zeros(3))
        if k == 0:
            est.update(t, ZERO, (0, 0, 0), tuple(acc), {})
            est.r = rotation((0, 0, 1), yaw) @ est.r   # the heading at the start is a free choice
        else:
            e = est.update(t, ZERO, tuple(gyro), tuple(acc), {})
            true_tilt = math.acos(r[2, 2])
            worst_tilt = max(worst_tilt, abs(e.tilt - true_tilt))
            worst_heading = max(worst_heading, abs(math.atan2(-r[0, 1], r[1, 1]) - e.heading))
        r_prev = r
    assert worst_tilt < math.radians(0.5)
    assert worst_heading < math.radians(0.5)


def test_tilt_converges_from_the_accelerometer_alone() -> None:
    est = PoseEstimator(tau_tilt=0.5)
    est.update(0.0, ZERO, (0, 0, 0), (0.0, 0.0, 0.0), {})     # in the air: no valid 'up', identity kept
    tilt = math.radians(20)
    acc = (0.0, 9.81 * math.sin(tilt), 9.81 * math.cos(tilt))  # pitched forward by 20 deg, gyro silent
    for k in range(1, 300):
        e = est.update(0.02 * k, ZERO, (0, 0, 0), acc, {})
    assert e.tilt == pytest.approx(tilt, abs=math.radians(0.2))
    assert e.tilt_corrected


def test_leg_odometry_tracks_a_shuffling_walk() -> None:
    """Truth by construction: feet flat on the ground, torso upright, alternate stance feet that do not
    move while they carry the robot; the torso position follows from the kinematics of the stance leg."""
    est = PoseEstimator()
    dt = 0.02
    stance_world = {"rf": None, "lf": None}
    torso = np.array([0.0, 0.0, 0.0])
    errors = []
    for k in range(400):
        t = k * dt
        phase = 2 * math.pi * t / 1.0
        # hip pitch swings the legs in antiphase; with an upright torso the stance foot moving back
        # relative to the torso means the torso moves forward
        q = dict(ZERO, rlj3=0.25 * math.sin(phase), llj3=-0.25 * math.sin(phase),
                 rlj5=-0.25 * math.sin(phase), llj5=0.25 * math.sin(phase))
        stance = "rf" if math.cos(phase) < 0 else "lf"   # the foot that moves back relative to the torso
        p_st = leg_fk(stance, q)[0] - np.array([0, 0, 0.01])
        if stance_world[stance] is None:
            if k == 0:
                torso = np.array([0.0, 0.0, -p_st[2]])
            stance_world = {"rf": None, "lf": None}
            stance_world[stance] = torso + p_st
            stance_world[stance][2] = 0.0
        torso = stance_world[stance] - p_st
        forces = {stance: (0.0, 0.0, 40.0), ("lf" if stance == "rf" else "rf"): (0.0, 0.0, 5.0)}
        # the estimator sees the angles as printed (0.01 deg) and a quiet IMU
        q_seen = {n: math.radians(round(math.degrees(v), 2)) for n, v in q.items()}
        e = est.update(t, q_seen, (0, 0, 0), (0.0, 0.0, 9.81), forces)
        errors.append(np.linalg.norm(np.array(e.position) - torso))
    assert torso[1] > 0.3                     # it did walk forward (about 0.1 m a step)
    assert max(errors) < 1e-3                 # mm: only the angle print quantisation remains
    assert 0.3 < e.height < 0.385             # legs apart: lower than standing straight
