"""Standing 10 s with every servo target at 0, against the reference figures: torso centre 0.385 m
when standing (sim/reference/nao_model.json), 0.3829 m measured on the real server and FRP 22.59 N
a foot (tests/simspark/recordings/PROVENANCE.md)."""
from __future__ import annotations

import numpy as np
import pytest

from sim.record import Recorder, Recording
from sim.world import World, quat_to_rot

MASS = 4.6071
G = 9.81


@pytest.fixture(scope="module")
def run() -> tuple[World, Recorder]:
    w = World()
    w.reset(x=0.3, y=-0.2, heading_deg=30.0)       # beam: torso at z 0.4, drops ~1.5 cm
    rec = Recorder()
    w.record(rec)
    w.step(500)                                     # 10 s at 0.02 s
    return w, rec


def _R(rec: Recorder) -> Recording:
    assert rec.meta is not None
    return Recording(rec.frames(), rec.meta)


def test_torso_height_after_settling(run: tuple[World, Recorder]) -> None:
    _, rec = run
    r = _R(rec)
    t, z = r.field("time"), r.field("torso_pos")[:, 2]
    settled = z[t >= 1.0]
    assert np.all(np.abs(settled - 0.385) <= 0.005), (settled.min(), settled.max())
    assert z[0] < 0.4  # it dropped from the beam height


def test_torso_moves_less_than_1cm(run: tuple[World, Recorder]) -> None:
    _, rec = run
    r = _R(rec)
    t, p = r.field("time"), r.field("torso_pos")
    settled = p[t >= 1.0]
    drift = np.linalg.norm(settled - settled[0], axis=1).max()
    assert drift < 0.01, drift
    # and it stayed where it was beamed (horizontal)
    assert np.linalg.norm(p[:, :2] - [0.3, -0.2], axis=1).max() < 0.01


def test_foot_forces_carry_the_weight(run: tuple[World, Recorder]) -> None:
    _, rec = run
    r = _R(rec)
    t = r.field("time")
    ff = r.field("foot_force")            # (steps, 2, 3), foot frame
    bq = r.field("body_quat")             # (steps, B, 4)
    names = rec.meta["body_names"]
    feet = [names.index("rfoot"), names.index("lfoot")]
    for k in np.nonzero(t >= 1.0)[0]:
        total = sum(quat_to_rot(bq[k, b]) @ ff[k, side] for side, b in enumerate(feet))
        assert total[2] == pytest.approx(MASS * G, rel=0.02), (t[k], total)
        assert abs(total[0]) < 0.02 * MASS * G and abs(total[1]) < 0.02 * MASS * G
    # symmetric stance: each foot about half (the real server printed 22.59 N each)
    last = ff[-1, :, 2]
    assert last == pytest.approx([MASS * G / 2] * 2, rel=0.02)
    # centre of pressure on the sole (c.z = -0.01 in the foot frame) and under the foot
    cop = r.field("foot_cop")[-1]
    assert cop[:, 2] == pytest.approx([-0.01, -0.01], abs=1e-6)
    assert np.all(np.abs(cop[:, 0]) < 0.04) and np.all(np.abs(cop[:, 1]) < 0.08)


def test_imu_at_rest(run: tuple[World, Recorder]) -> None:
    w, _ = run
    s = w.sensors()
    np.testing.assert_allclose(s.acc, [0, 0, G], atol=0.02)   # server reads (0.00 0.00 9.81)
    np.testing.assert_allclose(s.gyro, 0.0, atol=1e-3)
    assert not s.fallen
    assert s.heading_deg == pytest.approx(30.0, abs=0.5)
    np.testing.assert_allclose(s.q, 0.0, atol=1e-3)
