"""The demo end to end over the HIL (real cpgwalk-fw, host-local UDP bus): learn the teacher (robot on
the test stand), store, walk a few metres on the CPG alone from the stored parameters.

Checked against measurements the demo does not make itself: the walk's bus log against the
teacher file with the phase found here by a least-squares search (not the demo's stored phase),
the distance against the simulator's recording, the test stand against the foot contacts, the
handover against the teacher's own steps per tick.
"""
from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np
import pytest

from hil.bustrace import read_bus_log
from hil.demo import DemoOptions, default_teacher, run_demo
from hil.firmware import FW_BIN
from sim.record import load_recording
from teachers.metrics import amplitude
from teachers.playback import LoopedTeacher
from teachers.teacher_file import read_teacher

pytestmark = pytest.mark.skipif(not FW_BIN.exists(), reason=f"{FW_BIN} not built (make firmware)")

WALK_M = 4.0
LINE = re.compile(r"^walked (\d+\.\d\d) m in (\d+\.\d\d) s \((\d+\.\d\d\d) m/s\), lateral drift ([+-]\d+\.\d\d) m, falls (\d+)$")


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, str, int]:
    import contextlib
    import io
    out = tmp_path_factory.mktemp("demo")
    o = DemoOptions(teacher=default_teacher(), out=out, walk_m=WALK_M, walk_s=20.0, bus="udp",
                    port=56000 + (os.getpid() % 500) * 8, progress=False)
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc, report = run_demo(o)
    return out, report, buf.getvalue(), rc


def test_summary_line_and_a_walk_of_several_metres(demo: tuple) -> None:
    out, report, text, rc = demo
    assert rc == 0
    last = text.strip().splitlines()[-1]
    m = LINE.match(last)
    assert m, f"last line is not the summary line: {last!r}"
    dist, t, v, lat, falls = float(m[1]), float(m[2]), float(m[3]), float(m[4]), int(m[5])
    assert falls == 0
    assert dist >= WALK_M and t > 0 and abs(v - dist / t) < 2e-3
    # the simulator's own recording of the walk: the torso really went that far along the start heading
    rec = load_recording(out / "walk" / "run.npz")
    tp = rec.field("torso_pos")
    assert not rec.field("fallen").any()
    x0, y0, h0 = rec.meta["start"]          # the pose after settling: the walk's start frame
    c, s = np.cos(np.radians(h0)), np.sin(np.radians(h0))
    dx, dy = tp[-1, 0] - x0, tp[-1, 1] - y0
    assert c * dx + s * dy == pytest.approx(dist, abs=0.01)
    assert -s * dx + c * dy == pytest.approx(lat, abs=0.01)
    assert np.hypot(dx, dy) >= WALK_M
    for name in ("fig2_rhythm.png", "fig3_joints.png", "fig5_strip.png", "path.png", "handover.png", "reflex.png"):
        p = out / name
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000, name


def test_the_learned_cpg_reproduces_the_teacher_within_3_percent(demo: tuple) -> None:
    """Servo targets on the walk's bus (teacher off, parameters loaded) against the teacher file,
    aligned by the single time shift that fits best (searched here on a 1 ms grid over a period)."""
    out, report, _, _ = demo
    tch = read_teacher(default_teacher())
    bt = read_bus_log(out / "walk" / "bus.log")
    cols = [bt.col(j) for j in tch.joints]
    y = bt.targets[:, cols]
    t_cpg = report["walk"]["t_cpg_s"]
    k_cpg = int(np.searchsorted(bt.t, t_cpg - 1e-9))
    assert np.all(np.isfinite(bt.teacher[:k_cpg, cols])), "soft start: the teacher ramps the robot in"
    assert np.all(np.isnan(bt.teacher[k_cpg:, cols])), "from the handover on, no teacher on the bus"
    # the controller's commands on the bus: learn at tick 1, then load slot 0 and free_run at the handover
    assert bt.commands == [(1, 1, 0), (k_cpg + 1, 5, 0), (k_cpg + 1, 3, 0)]
    # the soft start's handover to the loaded CPG: no step beyond the teacher's own largest per tick
    tt = np.arange(0.0, 20 * tch.period, bt.tick_s)
    own = np.abs(np.diff(LoopedTeacher(tch).at(tt), axis=0)).max()
    assert np.abs(y[k_cpg] - y[k_cpg - 1]).max() <= own * 1.02
    ok = np.all(np.isfinite(y), axis=1) & (bt.t >= t_cpg - 1e-9)
    assert ok.sum() > 100
    t, y = bt.t[ok], y[ok]
    loop = LoopedTeacher(tch)
    shifts = np.arange(0.0, tch.period, 0.001)
    cost = [float(np.sum((loop.at(t + s) - y) ** 2)) for s in shifts]
    best = float(shifts[int(np.argmin(cost))])
    ref = loop.at(t + best)
    amp = amplitude(loop.at(np.arange(0.0, tch.period, 0.001)))
    moving = amp >= 1e-3
    err = np.sqrt(np.mean((y - ref) ** 2, axis=0))
    rms = 100.0 * err[moving] / amp[moving]
    assert moving.sum() >= 6 and np.all(rms <= 3.0), dict(zip(np.array(tch.joints)[moving], rms.round(3)))
    assert np.all(err[~moving] <= 1.5e-4)    # held joints: at their posture, to the wire's resolution
    # and the phase found is the one the demo stored the parameters at (within a tick)
    d = (best - (report["learn"]["t_store"] - t_cpg)) % tch.period
    assert min(d, tch.period - d) <= 0.02 + 1e-3


def test_handover_without_a_jerk_and_the_shadow_is_the_firmware(demo: tuple) -> None:
    out, report, _, _ = demo
    tch = read_teacher(default_teacher())
    bt = read_bus_log(out / "learn" / "bus.log")
    cols = [bt.col(j) for j in tch.joints]
    y = bt.targets[:, cols]
    t_free = report["learn"]["sim_s"]
    k_free = int(np.searchsorted(bt.t, t_free - 1e-9))
    assert bt.mode[k_free] == 3 and bt.mode[k_free - 1] != 3
    assert np.all(np.isnan(bt.teacher[k_free + 1:, cols[0]])), "teacher still on the bus after free running"
    # the teacher's own largest step per tick, sampled at the tick rate over many periods
    tt = np.arange(0.0, 20 * tch.period, bt.tick_s)
    own = np.abs(np.diff(LoopedTeacher(tch).at(tt), axis=0)).max()
    # through the blend and the switch to F = 0, no target moves by more than the teacher itself does
    lo = max(1, int(np.searchsorted(bt.t, report["learn"]["handover"]["t_blend"])) - 20)
    steps = np.abs(np.diff(y[lo - 1:], axis=0))
    assert np.nanmax(steps) <= own * 1.02 + 2e-4
    assert report["learn"]["shadow_mismatched_ticks"] == 0 and report["learn"]["shadow_compared_ticks"] == bt.n


def test_the_walk_steers_with_the_heading_reflex_the_model_predicts(demo: tuple) -> None:
    """The teacher names a heading reflex, so the walk's controller runs it (cpgwalk-fw
    --heading-reflex): the hip yaw-pitch targets on the walk's bus are what the double model
    (teachers.heading) makes of the IMU_GYRO frames on the same bus, tick by tick, to the wire's
    resolution (1e-4 rad), and the reflex does act (the robot's yaw moves a foot)."""
    from hil.bustrace import read_bus_log
    from hil.reflex_plot import reflex_trace
    from teachers.heading import HeadingParams, HeadingReflex
    out, report, _, _ = demo
    assert report["heading_reflex"] is not None, "the committed teacher walks with a heading reflex"
    bt = read_bus_log(out / "walk" / "bus.log")
    assert bt.commands[0][:2] == (1, 1)          # learn at tick 1: the reflex starts from 0 there
    assert np.isfinite(bt.gyro_z[1:]).all(), "every tick after the first has a fresh gyro sample"
    tr = reflex_trace(out / "walk" / "bus.log", HeadingParams.from_json(report["heading_reflex"]))
    want = np.array([HeadingReflex.offsets(u) for u in tr["u"]])
    got = np.stack([tr["rlj1"], tr["llj1"]], axis=1)
    assert np.abs(got - want).max() <= 1.5e-4
    assert np.abs(got).max() > 5e-3


def test_the_robot_hangs_clear_of_the_ground_while_it_learns(demo: tuple) -> None:
    out, _, _, _ = demo
    rec = load_recording(out / "learn" / "run.npz")
    t = rec.field("time")
    contacts = rec.field("foot_n")
    held = t > 1.2     # the stand lifts it within its first second
    assert held.sum() > 1000 and int(contacts[held].sum()) == 0
    assert not rec.field("fallen").any()


def test_acceptance_needs_stored_parameters(tmp_path: Path) -> None:
    from hil.__main__ import main
    assert main(["acceptance", "--out", str(tmp_path), "--no-progress"]) == 2


def test_demo_json_is_complete(demo: tuple) -> None:
    out, report, _, _ = demo
    data = json.loads((out / "demo.json").read_text())
    assert data["learn"]["sim_s"] > 0 and data["learn"]["wall_s"] > 0
    assert data["walk"]["distance_m"] >= WALK_M and not data["walk"]["fell"]


def test_what_is_learned_does_not_depend_on_the_robot(demo: tuple, tmp_path: Path) -> None:
    """The controller has no sensory input into the CPG: learning with the robot on the ground
    (the teacher walking it, open loop) stores byte-identical parameters to learning on the stand."""
    from hil.run import RunConfig, run_hil
    out, report, _, _ = demo
    taught = Path(report["taught"])
    t_free = report["learn"]["sim_s"]
    cfg = RunConfig(scenario="learn", seconds=t_free + 3.0, teacher=taught, out=tmp_path / "ground", bus="udp",
                    port=56004 + (os.getpid() % 500) * 8, store_slot=0, store_phase=0.0, pictures=False, progress=False)
    res = run_hil(cfg)
    assert res.ok, res.error
    assert res.summary["switched_to_free_at_s"] == pytest.approx(t_free, abs=1e-9)
    stand = sorted((out / "learn" / "nv").iterdir())
    ground = sorted((tmp_path / "ground" / "nv").iterdir())
    assert [p.name for p in stand] == [p.name for p in ground] and stand
    for a, b in zip(stand, ground):
        assert a.read_bytes() == b.read_bytes()


def test_a_walk_that_ends_before_the_cpg_takes_over_is_a_clear_error(demo: tuple, tmp_path: Path) -> None:
    """The soft start blends the teacher in first; a walk shorter than that never reaches the CPG
    (was: IndexError in the figure of the CPG's walk). The stored parameters of the demo, copied."""
    import shutil

    from hil.demo import DemoError
    out, report, _, _ = demo
    shutil.copytree(out / "learn" / "nv", tmp_path / "learn" / "nv")
    shutil.copy(out / "learned.json", tmp_path / "learned.json")
    o = DemoOptions(teacher=default_teacher(), out=tmp_path, walk_m=WALK_M, walk_s=0.5, bus="udp",
                    port=56002 + (os.getpid() % 500) * 8, progress=False)
    with pytest.raises(DemoError) as info:
        run_demo(o, do_learn=False, do_walk=True)
    assert info.value.code == 1
    msg = str(info.value)
    m = re.fullmatch(r"the walk ended at 0\.50 s \(--walk-s\), before the stored CPG took over at (\d+\.\d\d) s "
                     r"\(the soft start's blend-in\): nothing was walked on the CPG alone; see (.*)", msg)
    assert m, msg
    assert float(m[1]) == pytest.approx(report["walk"]["t_cpg_s"], abs=0.011) and m[2] == str(tmp_path / "walk")
    assert (tmp_path / "learn" / "nv").is_dir()   # the stored parameters were not set aside
