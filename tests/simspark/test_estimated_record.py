"""Pictures of a run on the server come from the joint angles and the estimated torso pose
(sim/simspark/estimated_record.py). Checked against our simulator, which knows every body's pose:
the forward kinematics through the model's hinges against ODE's bodies, and the world placement of
the estimate (beam position and heading) against the ground truth at the start."""
from __future__ import annotations

import math

import numpy as np
import pytest

from sim import render
from sim.options import WorldOptions
from sim.record import load_recording
from sim.simspark.estimated_record import BodyKinematics, EstimatedRecorder, rot_to_quat
from sim.simspark.ode_device import OdeDevice
from sim.world import World, quat_to_rot

POSTURE = {"hj1": 0.4, "hj2": -0.3, "raj1": -0.7, "raj2": -0.5, "raj3": 0.6, "raj4": 0.5, "laj3": 0.6,
           "laj4": -0.4, "rlj1": -0.3, "rlj2": -0.2, "rlj3": 0.5, "rlj4": -0.8, "rlj5": 0.3, "rlj6": 0.2,
           "llj1": -0.2, "llj2": 0.2, "llj3": -0.2, "llj4": -0.4, "llj5": 0.4, "llj6": -0.2}


def test_body_kinematics_match_our_simulators_bodies() -> None:
    w = World(WorldOptions(fixed_torso=True))   # on a stand: every joint reaches its target
    w.reset(z=1.0, heading_deg=30.0)
    w.set_targets(POSTURE)
    w.step(100)
    s = w.sensors()
    assert abs(s.q[w.model.joint_index("rlj4")] + 0.8) < 0.01       # the posture was reached
    pos, rot = BodyKinematics(w.model).poses(w.joint_angles())   # exact (s.q is printed to 0.01 deg)
    r_t, p_t = quat_to_rot(s.torso_quat), s.torso_pos
    for i, b in enumerate(w.body_names):
        bp, bq = w.body_pose(b)
        assert np.linalg.norm(p_t + r_t @ pos[i] - bp) < 5e-4, b              # measured 4e-5 m
        assert np.abs(quat_to_rot(bq) - r_t @ rot[i]).max() < 1e-4, b


def test_rot_to_quat_inverts_quat_to_rot() -> None:
    rng = np.random.default_rng(3)
    for _ in range(200):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q = q if q[0] >= 0 else -q
        assert np.allclose(rot_to_quat(quat_to_rot(q)), q, atol=1e-12)


def test_estimated_recording_is_placed_at_the_beam_and_renders(tmp_path) -> None:  # noqa: ANN001
    beam = (1.5, -0.7, 40.0)
    dev = OdeDevice(beam=beam)
    f = dev.start()
    est = EstimatedRecorder(beam)
    est.add(f, 0.0)
    for k in range(1, 26):
        f = dev.step()
        est.add(f, 0.02 * k)
    rec_path = est.save(tmp_path / "est.npz")
    rec = load_recording(rec_path)
    assert rec.meta["pose"] == "estimated" and rec.field("body_pos").shape == (26, 23, 3)
    # standing still: the estimated torso is where our simulator puts it (the beam, at the rest
    # height) and faces the beam heading
    truth = f.truth
    tp = rec.field("torso_pos")[-1]
    assert np.linalg.norm(tp[:2] - truth["position"][:2]) < 0.01
    assert abs(tp[2] - truth["position"][2]) < 0.01
    heading = math.degrees(math.atan2(*quat_to_rot(rec.field("torso_quat")[-1])[:, 1][[1, 0]]))
    assert heading == pytest.approx(truth["heading_deg"], abs=0.5)
    # the feet (from the joint angles) are on the ground, not floating or sunk
    names = rec.meta["body_names"]
    for foot in ("rfoot", "lfoot"):
        assert abs(rec.field("body_pos")[-1, names.index(foot), 2] - 0.01) < 0.01
    assert not rec.field("fallen").any()
    for png in (render.snapshot_strip(rec, tmp_path / "s.png"), render.path_plot(rec, tmp_path / "p.png")):
        assert png.read_bytes()[:4] == b"\x89PNG"
