"""The model as built in ODE against the SimSpark reference (sim/reference/nao_model.json)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from sim import make_model
from sim.model import DEFAULT_MODEL, load_model
from sim.world import World

REPO = Path(__file__).resolve().parents[2]
REF = json.loads((REPO / "sim" / "reference" / "nao_model.json").read_text())
REF_BODIES = {b["name"]: b for b in REF["bodies"]}
REF_JOINTS = {j["perceptor"]: j for j in REF["joints"]}


@pytest.fixture(scope="module")
def world() -> World:
    w = World()
    w.reset(x=0.0, y=0.0, heading_deg=90.0, z=0.4)   # heading 90: model frame = world frame
    return w


def test_committed_model_file_is_the_reference_converted() -> None:
    assert DEFAULT_MODEL.read_text() == make_model.render(make_model.convert(REF))


def test_counts_and_joint_order() -> None:
    m = load_model()
    assert len(m.bodies) == REF["totals_derived"]["n_bodies"] == 23
    assert len(m.joints) == REF["totals_derived"]["n_hinge_joints"] == 22
    # canonical order = the reference's perceptor order
    assert list(m.joint_names) == [j["perceptor"] for j in REF["joints"]]


def test_every_body_mass_and_inertia_read_back_from_ode(world: World) -> None:
    total = 0.0
    for name, ref in REF_BODIES.items():
        mass, centre, inertia = world.body_mass(name)
        assert mass == pytest.approx(ref["mass_kg"], rel=1e-12), name
        total += mass
        np.testing.assert_allclose(centre, 0.0, atol=1e-15, err_msg=name)
        np.testing.assert_allclose(np.diag(inertia), ref["inertia_diag_kgm2_derived"], rtol=2e-7, err_msg=name)
        np.testing.assert_allclose(inertia - np.diag(np.diag(inertia)), 0.0, atol=1e-15, err_msg=name)
    assert total == pytest.approx(REF["totals_derived"]["total_mass_kg"], abs=1e-12)


def test_every_body_rest_position(world: World) -> None:
    torso, _ = world.body_pose("torso")
    for name, ref in REF_BODIES.items():
        p, q = world.body_pose(name)
        np.testing.assert_allclose(p - torso, ref["rest_pos_rel_torso_m"], atol=1e-12, err_msg=name)
        np.testing.assert_allclose(q, [1, 0, 0, 0], atol=1e-12, err_msg=name)


def test_every_anchor_axis_limit_and_parameter_at_rest(world: World) -> None:
    torso, _ = world.body_pose("torso")
    common = REF["joint_common_params"]
    for name, ref in REF_JOINTS.items():
        h = world.hinge(name)
        np.testing.assert_allclose(h["anchor"] - torso, ref["anchor_rel_torso_m"], atol=1e-12, err_msg=name)
        np.testing.assert_allclose(h["anchor2"] - torso, ref["anchor_rel_torso_m"], atol=1e-12, err_msg=name)
        axis = np.array(ref["axis_model_frame"], dtype=float)
        np.testing.assert_allclose(h["axis"], axis / np.linalg.norm(axis), atol=1e-12, err_msg=name)
        assert h["angle"] == pytest.approx(0.0, abs=1e-12)
        assert h["bodies"] == [ref["child_body(ODE body1)"], ref["parent_body(ODE body2)"]], name
        p = h["params"]
        assert p["LoStop"] == pytest.approx(math.radians(ref["lower_deg"]), rel=1e-15), name
        assert p["HiStop"] == pytest.approx(math.radians(ref["upper_deg"]), rel=1e-15), name
        assert p["FMax"] == ref["fmax_Nm"] == 10
        assert p["StopERP"] == common["dParamStopERP"] == 0.8
        assert p["StopCFM"] == common["dParamStopCFM"] == 1e-8
        assert p["CFM"] == common["dParamCFM (setCFM 0)"]
        assert p["Bounce"] == common["dParamBounce (joint-stop bounce)"] == 1
        assert p["FudgeFactor"] == common["dParamFudgeFactor"]
        assert world._s.vmax[world.model.joint_index(name)] == ref["max_abs_speed_rad_s"]


def test_heading_rotates_the_whole_robot() -> None:
    w = World()
    w.reset(x=1.0, y=-2.0, heading_deg=0.0, z=0.4)    # faces world +x: model y -> world x
    torso, _ = w.body_pose("torso")
    np.testing.assert_allclose(torso, [1.0, -2.0, 0.4], atol=1e-15)
    for name, ref in REF_JOINTS.items():
        ax, ay, az = ref["anchor_rel_torso_m"]
        np.testing.assert_allclose(w.hinge(name)["anchor"] - torso, [ay, -ax, az], atol=1e-12, err_msg=name)
    assert w.sensors().heading_deg == pytest.approx(0.0, abs=1e-9)


def test_total_mass_com_and_height(world: World) -> None:
    s = world.sensors()
    torso = s.torso_pos
    np.testing.assert_allclose(s.com - torso, REF["totals_derived"]["com_rel_torso_m_rest_pose"], atol=5e-7)
    # extent of the collision shapes at rest: sole of the feet to the top of the head sphere
    m = world.model
    lows, highs = [], []
    for b in m.bodies:
        if not b.collider:
            continue
        p, _ = world.body_pose(b.name)
        half = b.lengths[2] / 2 if b.shape == "box" else (b.radius if b.shape == "sphere" else b.radius + b.length / 2)
        lows.append(p[2] - half)
        highs.append(p[2] + half)
    assert min(lows) - torso[2] == pytest.approx(REF["totals_derived"]["sole_z_rel_torso_m"], abs=1e-12)
    assert max(highs) - torso[2] == pytest.approx(REF["totals_derived"]["head_top_z_rel_torso_m"], abs=1e-12)
    assert max(highs) - min(lows) == pytest.approx(REF["totals_derived"]["standing_height_m"], abs=1e-12)
