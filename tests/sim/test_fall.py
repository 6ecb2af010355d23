"""A push on the torso makes the robot fall and the fall is detected; a small one does not."""
from __future__ import annotations

import math

import numpy as np

from sim.options import WorldOptions
from sim.world import World


def _tilt_deg(quat: np.ndarray) -> float:
    w, x, y, z = quat
    return math.degrees(math.acos(max(-1.0, min(1.0, 1 - 2 * (x * x + y * y)))))


def test_strong_push_makes_it_fall_and_the_fall_is_detected() -> None:
    w = World()
    w.reset(heading_deg=0.0, settle_s=1.0)         # faces world +x
    assert not w.fallen
    w.push([40.0, 0.0, 0.0], 0.2)                  # 8 N·s forward at the torso centre
    n = w.step(150, stop_on_fall=True)
    s = w.sensors()
    assert s.fallen and n < 150
    opts = WorldOptions()
    assert s.torso_pos[2] < opts.fall_height or _tilt_deg(s.torso_quat) > opts.fall_tilt_deg
    # it fell forward (+x): the torso moved that way
    assert s.torso_pos[0] > 0.05
    # and keeps lying: continue without stopping, the flag stays latched, the torso ends low
    w.step(150)
    assert w.fallen and w.sensors().torso_pos[2] < 0.2


def test_small_push_is_survived() -> None:
    w = World()
    w.reset(heading_deg=0.0, settle_s=1.0)
    w.push([5.0, 0.0, 0.0], 0.1)
    w.step(150, stop_on_fall=True)
    s = w.sensors()
    assert not s.fallen
    assert _tilt_deg(s.torso_quat) < 1.0 and abs(s.torso_pos[2] - 0.385) < 0.005


def test_reset_clears_the_fall() -> None:
    w = World()
    w.reset(settle_s=0.5)
    w.push([0.0, 60.0, 0.0], 0.2)
    w.step(150)
    assert w.fallen
    w.reset()
    assert not w.fallen and not w.sensors().fallen
