"""Against messages recorded from a live rcssserver3d 0.7.3 (tests/simspark/recordings/) and
the standing height measured on it (recordings/PROVENANCE.md): the same robot standing, seen through the same
perceptors (the server prints 2 decimals, so compare rounded values)."""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from sim.world import World

REPO = Path(__file__).resolve().parents[2]
MESSAGES = (REPO / "tests" / "simspark" / "recordings" / "messages_realtime.txt").read_text().splitlines()


def _standing_message() -> str:
    i = next(k for k, line in enumerate(MESSAGES) if line.startswith("ONE FULL PERCEPTOR MESSAGE WHILE STANDING"))
    return MESSAGES[i + 1]


def _vec(msg: str, pattern: str) -> list[float]:
    m = re.search(pattern, msg)
    assert m, pattern
    return [float(v) for v in m.groups()]


def _r2(v: float) -> float:
    return round(v, 2) + 0.0     # -0.00 == 0.00


@pytest.fixture(scope="module")
def standing() -> World:
    w = World()
    w.reset()                      # beam, like the recorded run
    w.step(100)                    # "after beam + 100 cycles"
    return w


def test_foot_force_sensors_match_the_server(standing: World) -> None:
    msg = _standing_message()
    s = standing.sensors()
    for side, name in enumerate(("rf", "lf")):
        c = _vec(msg, rf"\(FRP \(n {name}\) \(c (\S+) (\S+) (\S+)\) \(f \S+ \S+ \S+\)")
        f = _vec(msg, rf"\(FRP \(n {name}\) \(c \S+ \S+ \S+\) \(f ([-\d.]+) ([-\d.]+) ([-\d.]+)\)")
        assert [_r2(v) for v in s.foot_cop[side]] == [v + 0.0 for v in c], name
        assert s.foot_force[side][:2] == pytest.approx(f[:2], abs=0.006)
        assert s.foot_force[side][2] == pytest.approx(f[2], abs=0.02)   # 22.59 N on the server


def test_imu_and_joints_match_the_server(standing: World) -> None:
    msg = _standing_message()
    s = standing.sensors()
    acc = _vec(msg, r"\(ACC \(n torso\) \(a (\S+) (\S+) (\S+)\)\)")
    gyr = _vec(msg, r"\(GYR \(n torso\) \(rt (\S+) (\S+) (\S+)\)\)")
    assert [_r2(v) for v in s.acc] == [v + 0.0 for v in acc]
    assert [_r2(math.degrees(v)) for v in s.gyro] == [v + 0.0 for v in gyr]
    for name, deg in re.findall(r"\(HJ \(n (\w+)\) \(ax (\S+)\)\)", msg):
        assert _r2(math.degrees(s.q[standing.model.joint_index(name)])) == float(deg) + 0.0, name


def test_standing_height_matches_the_server(standing: World) -> None:
    # tests/simspark/recordings/PROVENANCE.md: all joints held at 0 by P control, the torso centre settles at 0.3829 m
    assert standing.sensors().torso_pos[2] == pytest.approx(0.3829, abs=0.002)


def test_saturated_head_yaw_rate_matches_the_server() -> None:
    """(he1 -100) on the server: clamped, -7.027°/cycle measured. The servo saturates the same way."""
    line = next(l for l in MESSAGES if l.startswith("commanded (he1 -100)"))
    seq = [float(v) for v in line.split(":", 1)[1].strip(" []").split(",")]
    server = float(np.mean(np.diff(seq)))
    w = World()
    w.reset(settle_s=1.0)
    w.set_targets({"hj1": math.radians(120.0)})
    w.step(1)                                       # gets up to speed
    q0 = w.sensors().q[0]
    w.step(8)
    ours = -math.degrees(w.sensors().q[0] - q0) / 8  # same magnitude, opposite direction
    assert ours == pytest.approx(server, abs=0.05)
