"""The committed walking teachers (teachers/walk*.csv): current, and walking open-loop; the gait
generator's limits and symmetry; the search end to end on a tiny budget."""
from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from teachers.heading import from_metadata
from teachers.gait import MIRROR, SPEED_LIMIT, TARGET_SPEED_LIMIT, Gait, GaitError, GaitSpec, load_params
from teachers.nao_joints import JOINTS
from teachers.search import repair, start_gait
from teachers.teacher_file import read_teacher

ROOT = Path(__file__).resolve().parents[2]
PY = sys.executable
COMMITTED = sorted((ROOT / "teachers").glob("walk*.json"))


def run(mod: str, *args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run([PY, "-m", mod, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def world_for(tch, **override):  # noqa: ANN001, ANN003, ANN201 - Teacher -> sim.world.World
    """The simulator as the teacher's figures were measured: its servo loop (open_loop: agent_loop,
    servo_kp, servo_predict; teachers.walk_eval.loop_of), with `override` on top."""
    from sim.options import WorldOptions
    from sim.world import World
    from teachers.walk_eval import loop_of
    return World(WorldOptions(**{**loop_of(json.loads(tch.metadata["open_loop"])), **override}))




def test_there_is_a_committed_teacher() -> None:
    assert (ROOT / "teachers" / "walk6.json").exists() and (ROOT / "teachers" / "walk6.csv").exists()


@pytest.mark.parametrize("params", COMMITTED, ids=lambda p: p.stem)
def test_committed_teacher_is_current(params: Path, tmp_path: Path) -> None:
    out = tmp_path / "regen.csv"
    r = run("teachers.gait", "--params", str(params), "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert out.read_bytes() == params.with_suffix(".csv").read_bytes(), \
        f"{params.with_suffix('.csv').name} is stale: run python -m teachers.gait --params {params} --out ..."


@pytest.mark.parametrize("params", COMMITTED, ids=lambda p: p.stem)
def test_committed_teacher_walks_open_loop(params: Path) -> None:
    """Play the CSV (not the parameters) for 5 s from the nominal start, open loop (no heading
    reflex even if the teacher has one): no fall, and the forward speed at least 60 % of the
    slowest of the 30 s walks its metadata reports (5 s include the 0.5 s blend-in from standing,
    and open-loop walks scatter)."""
    from teachers.walk_eval import StartCondition, play, teacher_targets
    tch = read_teacher(params.with_suffix(".csv"))
    meta = json.loads(tch.metadata["open_loop"])
    v_min = meta["speed_m_s"][0]
    assert meta["falls"] == 0 and v_min > 0.3
    w = world_for(tch)
    r = play(w, teacher_targets(tch, w.joint_names), 5.0, StartCondition(), meta.get("ramp_s", 0.5))
    assert not r.fell, r.line()
    assert r.distance / 5.0 > 0.6 * v_min, r.line()
    posture = json.loads(tch.metadata["posture"])
    assert set(posture) | set(tch.joints) == set(JOINTS)      # every joint is driven or held


@pytest.mark.parametrize("params", COMMITTED, ids=lambda p: p.stem)
def test_metadata_figures_come_from_playing_the_file(params: Path) -> None:
    """One of the metadata's five 30 s walks, replayed from the CSV (the simulator is
    deterministic): its speed, drift and heading lie inside the ranges the file reports (with the
    servo gain and the heading reflex the file says it was measured with)."""
    from teachers.walk_eval import play, start_conditions, teacher_targets
    tch = read_teacher(params.with_suffix(".csv"))
    meta = json.loads(tch.metadata["open_loop"])
    assert meta.get("heading_reflex") == (json.loads(tch.metadata["heading_reflex"]) if "heading_reflex" in tch.metadata else None)
    cond = start_conditions(meta["starts"], meta["conditions_seed"])[1]
    w = world_for(tch)
    r = play(w, teacher_targets(tch, w.joint_names), meta["seconds"], cond, meta["ramp_s"], from_metadata(tch.metadata))
    assert meta["speed_m_s"][0] <= round(r.speed, 3) <= meta["speed_m_s"][1], r.line()
    assert meta["lateral_m"][0] <= round(r.lateral, 2) <= meta["lateral_m"][1], r.line()
    assert meta["heading_deg"][0] <= round(r.heading_change_deg, 1) <= meta["heading_deg"][1], r.line()
    assert not r.fell or meta["falls"] > 0


def _dense(g: Gait, n: int = 4000) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    t = np.linspace(0.0, 2 * g.period, n)
    return t, g.angles(t)


@pytest.mark.parametrize("joint_set,harmonics", [("pitch6", 2), ("pitch6", 3), ("leg12", 2)])
@pytest.mark.parametrize("bound", [TARGET_SPEED_LIMIT, SPEED_LIMIT], ids=["target-bound", "motor-limit"])
def test_repaired_random_gaits_respect_limits_and_speed(joint_set: str, harmonics: int, bound: float) -> None:
    spec = GaitSpec(joint_set, harmonics)
    base = start_gait(spec).to_vector()
    rng = np.random.default_rng(7)
    for _ in range(30):
        x = base + rng.normal(0.0, 1.2, spec.size) * np.r_[0.1, np.ones(spec.size - 2), 1.0]
        g, _ = repair(Gait.from_vector(spec, x), bound)
        assert g.check(bound) == []
        t, q = _dense(g)
        for name, v in q.items():   # independent of check(): finite differences on a fine grid
            assert JOINTS[name].lower_rad <= v.min() and v.max() <= JOINTS[name].upper_rad, name
            assert np.abs(np.diff(v) / np.diff(t)).max() <= bound, name


@pytest.mark.parametrize("params", COMMITTED, ids=lambda p: p.stem)
def test_committed_teacher_joints_move_within_the_motor_limit(params: Path) -> None:
    """A teacher is servo targets: they may ask for more than the motor's 6.1395 rad/s (the fast
    gaits do); the joints of the simulated robot playing it do not move faster than that (0.1 %
    for ODE's velocity motor) unless the motor is at its torque limit and the ground drives the
    joint (an ankle at touch-down). In the in-step loop at the teacher's gain: there dq is the hinge's
    own rate; the server loop reports what the bridge sees, the difference of two printed angles over
    20 ms, which runs up to 5 % above the rate at the end of the step (a joint that just decelerated)."""
    from teachers.walk_eval import StartCondition, start_walk, teacher_targets
    tch = read_teacher(params.with_suffix(".csv"))
    w = world_for(tch, agent_loop="in-step")
    _, _, n, q, _ = start_walk(w, teacher_targets(tch, w.joint_names), 4.0, StartCondition(), 0.5)
    legs = [w.joint_names.index(j) for j in tch.joints]
    fmax = np.array([w.hinge(j)["params"]["FMax"] for j in tch.joints])
    peak = 0.0
    for k in range(n):
        w.step(1, targets=q[k:k + 1])
        s = w.sensors()
        v = np.abs(s.dq[legs])
        fast = v > 1.001 * SPEED_LIMIT
        assert np.all(np.abs(s.effort[legs])[fast] >= 0.999 * fmax[fast]), (w.time, np.array(tch.joints)[fast])
        peak = max(peak, float(v[~fast].max(initial=0.0)))
    assert not w.fallen
    assert 0.5 * SPEED_LIMIT < peak


def test_right_leg_is_the_mirrored_left_leg_half_a_period_later() -> None:
    g = start_gait(GaitSpec("leg12", 3))
    coef = dict(g.coef)
    coef["lj2"] = (0.05, 0.03, -0.02, 0.01, 0.0, 0.0, 0.0)
    coef["lj6"] = (-0.04, 0.02, 0.01, 0.0, 0.01, 0.0, 0.0)
    g = Gait(g.spec, g.period, coef, g.arm_pitch)
    t = np.linspace(0, 1, 77)
    now, later = g.angles(t), g.angles(t - g.period / 2)
    for j in g.spec.leg_joints:
        np.testing.assert_allclose(now["r" + j], MIRROR[j] * later["l" + j], atol=1e-12)
    assert MIRROR["lj2"] == -1 and MIRROR["lj3"] == 1


def test_infeasible_gait_is_refused() -> None:
    g = start_gait(GaitSpec())
    fast = Gait(g.spec, 0.2, {**g.coef, "lj3": (0.3, 1.2, 0.0, 0.0, 0.0)}, g.arm_pitch)   # 38 rad/s
    assert any("rad/s" in b for b in fast.check())
    with pytest.raises(GaitError, match="not feasible"):
        fast.to_teacher()


def test_bad_params_file_is_one_line_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text('{"gait": {"format": "cpgwalk-gait 1", "joint_set": "pitch6", "harmonics": 2}}')
    out = tmp_path / "x.csv"
    r = run("teachers.gait", "--params", str(bad), "--out", str(out))
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1 and str(bad) in r.stderr
    assert not out.exists()


def tiny_search(out: Path, workers: int) -> subprocess.CompletedProcess[str]:
    return run("teachers.search", "--out", str(out), "--generations", "2", "--popsize", "4", "--starts", "2",
               "--workers", str(workers), "--seconds", "2", "--final-seconds", "2", "--final-starts", "2",
               "--final-candidates", "1", "--no-progress", timeout=300)


def test_search_end_to_end_tiny(tmp_path: Path) -> None:
    out = tmp_path / "s"
    r = tiny_search(out, 2)
    assert r.returncode == 0, r.stderr[-2000:]
    gait, meta = load_params(out / "gait.json")
    assert gait.check() == []
    tch = read_teacher(out / "teacher.csv")          # the teacher format's own reader accepts it
    assert tch.joints == ("rlj3", "rlj4", "rlj5", "llj3", "llj4", "llj5")
    assert math.isclose(tch.period, gait.period, rel_tol=1e-9)
    assert json.loads(tch.metadata["open_loop"])["starts"] == 2 and tch.metadata["seed"] == "1"
    hist = json.loads((out / "history.json").read_text())
    assert [h["gen"] for h in hist] == [0, 1] and all(math.isfinite(h["best_cost"]) for h in hist)
    regen = tmp_path / "regen.csv"
    assert run("teachers.gait", "--params", str(out / "gait.json"), "--out", str(regen)).returncode == 0
    assert regen.read_bytes() == (out / "teacher.csv").read_bytes()


def test_search_is_reproducible_and_independent_of_the_worker_count(tmp_path: Path) -> None:
    """The fixed seed fixes the result: the same search on 1 and on 2 workers (tasks finishing in
    another order) chooses the same gait with the same figures."""
    a, b = tmp_path / "a", tmp_path / "b"
    assert tiny_search(a, 1).returncode == 0 and tiny_search(b, 2).returncode == 0
    assert (a / "teacher.csv").read_bytes() == (b / "teacher.csv").read_bytes()
    ha = [{k: v for k, v in h.items() if k != "wall_s"} for h in json.loads((a / "history.json").read_text())]
    hb = [{k: v for k, v in h.items() if k != "wall_s"} for h in json.loads((b / "history.json").read_text())]
    assert ha == hb
