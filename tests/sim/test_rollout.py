"""rollout(): outcome geometry, early stop at a fall, and the process pool."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim.rollout import RolloutPool, rollout
from sim.world import World


def _squat(w: World, n: int, amp: float) -> np.ndarray:
    t = (np.arange(n) + 1) * w.options.dt
    s = amp * (1 - np.cos(2 * np.pi * 1.5 * t))
    q = np.zeros((n, w.n_joints))
    for side in "rl":
        q[:, w.model.joint_index(f"{side}lj3")] = s
        q[:, w.model.joint_index(f"{side}lj4")] = -2 * s
        q[:, w.model.joint_index(f"{side}lj5")] = s
    return q


def test_standing_rollout_goes_nowhere() -> None:
    w = World()
    r = rollout(np.zeros((100, 22)), 2.0, world=w, x=1.0, y=2.0, heading_deg=135.0)
    assert not r.fell and r.fall_time is None
    assert abs(r.distance) < 0.01 and abs(r.lateral) < 0.01 and abs(r.heading_change_deg) < 0.5
    assert r.final_pos[:2] == pytest.approx((1.0, 2.0), abs=0.01)
    assert r.duration == pytest.approx(2.0)


def test_distance_and_lateral_are_in_the_start_frame() -> None:
    """Beam, then fall forward by a push: the displacement shows up as distance, not lateral,
    whatever the heading."""
    for heading in (0.0, 90.0, -150.0):
        w = World()
        w.reset(heading_deg=heading, settle_s=0.5)
        h = math.radians(heading)
        w.push([40 * math.cos(h), 40 * math.sin(h), 0.0], 0.2)
        w.step(60)
        from sim.rollout import outcome
        r = outcome(w)
        assert r.fell and r.distance > 0.1 and abs(r.lateral) < 0.3 * r.distance, (heading, r)


def test_stop_on_fall_ends_early_and_reports_the_time() -> None:
    w = World()
    q = np.zeros((500, 22))
    q[:, w.model.joint_index("rlj2")] = -0.6     # one hip thrown sideways while standing
    q[:, w.model.joint_index("llj2")] = -0.6
    q[:, w.model.joint_index("rlj3")] = 1.2
    r = rollout(q, 10.0, world=w)
    assert r.fell and r.fall_time is not None and r.duration == pytest.approx(r.fall_time) and r.duration < 10.0


def test_pool_gives_the_same_results_as_serial() -> None:
    w = World()
    trajs = [_squat(w, 150, a) for a in (0.05, 0.1, 0.2)]
    serial = [rollout(t, 3.0, world=w) for t in trajs]
    with RolloutPool(workers=2, seconds=3.0) as pool:
        par = pool.map(trajs, timeout=120)
    assert par == serial
