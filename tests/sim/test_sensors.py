"""IMU and foot sensors against physics: statics (centre of pressure under the centre of mass),
free fall (the accelerometer reads 0), and the gyro's sign and frame during a fall."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim.options import WorldOptions
from sim.record import Recorder, Recording
from sim.world import World, quat_to_rot


@pytest.mark.parametrize("ankle", [0.0, 0.06, -0.06])
def test_centre_of_pressure_is_under_the_centre_of_mass(ankle: float) -> None:
    """Standing still, the ground reaction balances gravity: the force-weighted CoP of both feet
    (FRP c and f, foot frames) lies on the vertical through the CoM. Leaning moves both. The exact
    sensors (the in-step loop: the server loop prints c to 0.01 m, as the server does)."""
    w = World(WorldOptions(agent_loop="in-step"))
    w.reset(heading_deg=120.0, settle_s=0.5, targets={"rlj5": ankle, "llj5": ankle})
    w.step(100)
    s = w.sensors()
    assert not s.fallen
    total, moment = np.zeros(3), np.zeros(2)
    for side, foot in enumerate(("rfoot", "lfoot")):
        p, q = w.body_pose(foot)
        R = quat_to_rot(q)
        f = R @ s.foot_force[side]
        total += f
        moment += f[2] * (p + R @ s.foot_cop[side])[:2]
    cop = moment / total[2]
    np.testing.assert_allclose(cop, s.com[:2], atol=1e-3)
    assert total[2] == pytest.approx(4.6071 * 9.81, rel=1e-3)


def test_lean_moves_the_centre_of_mass_forward() -> None:
    w = World()
    heading = 90.0                                   # robot +y = world +y
    ys = []
    for ankle in (-0.06, 0.0, 0.06):                 # lj5 positive = toes up = shank leans forward
        w.reset(heading_deg=heading, settle_s=1.0, targets={"rlj5": ankle, "llj5": ankle})
        ys.append(w.sensors().com[1])
    assert ys[0] < ys[1] < ys[2]


def test_accelerometer_reads_zero_in_free_fall() -> None:
    w = World()
    w.reset(z=5.0, heading_deg=33.0)
    w.step(10)                                       # 0.2 s of falling, no contact yet
    s = w.sensors()
    assert s.foot_contacts.sum() == 0
    # only the drag (0.01 N·s/m on every body at ~2 m/s) remains: ~0.1 m/s²
    np.testing.assert_allclose(s.acc, 0.0, atol=0.15)
    assert s.torso_vel[2] == pytest.approx(-9.81 * 0.2, rel=0.02)


def test_gyro_sign_and_frame_during_a_forward_fall() -> None:
    """Falling forward (towards the robot's +y) turns its z axis towards +y: a negative rotation
    about its own x axis (x = robot's right). Integrating the gyro gives the pitch change."""
    w = World()
    w.reset(heading_deg=200.0, settle_s=0.5)
    rec = Recorder()
    w.record(rec)
    yaw = math.radians(200.0 - 90.0)
    w.push([30.0 * -math.sin(yaw), 30.0 * math.cos(yaw), 0.0], 0.2)   # along the robot's +y
    w.step(30)
    assert rec.meta is not None
    r = Recording(rec.frames(), rec.meta)
    gyro = r.field("gyro")
    quat = r.field("torso_quat")
    k = int(np.argmax(np.abs(gyro[:, 0])))
    assert gyro[k, 0] < -0.5                                           # rad/s, about the torso's x
    up = np.array([quat_to_rot(q)[:, 2] for q in quat])
    fwd = np.array([math.cos(yaw + math.pi / 2), math.sin(yaw + math.pi / 2), 0.0])  # robot +y in world
    pitch = np.arctan2(up @ fwd, up[:, 2])                             # lean forward, rad
    m = np.nonzero(pitch < math.radians(30))[0][-1]                    # while the tilt is moderate
    integrated = -np.cumsum(gyro[:, 0]) * w.options.dt
    assert pitch[m] > 0.1
    assert integrated[m] == pytest.approx(pitch[m], rel=0.1, abs=0.02)
