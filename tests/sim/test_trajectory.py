"""The trajectory reader (the teacher format's one reader without the teacher rules) and open-loop playback."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sim.options import WorldOptions
from sim.rollout import rollout
from sim.trajectory import TrajectoryError, read_trajectory
from sim.world import World



def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "traj.csv"
    p.write_text(text)
    return p


def test_reads_comments_header_and_rows(tmp_path: Path) -> None:
    p = _write(tmp_path, "# format: cpgwalk-teacher 1\n# period: 0.5\n\nt,rlj3,llj3\n0,0.1,-0.1\n0.25,0.2,-0.2\n")
    tr = read_trajectory(p, ["rlj3", "llj3"])
    assert tr.joints == ("rlj3", "llj3")
    assert tr.metadata["period"] == "0.5"
    np.testing.assert_array_equal(tr.t, [0, 0.25])
    assert tr.duration == pytest.approx(0.5)
    # linear interpolation, and looping wraps from the last sample back to the first
    np.testing.assert_allclose(tr.sample(np.array([0.125, 0.375, 0.625])),
                               [[0.15, -0.15], [0.15, -0.15], [0.15, -0.15]])
    np.testing.assert_allclose(tr.sample(np.array([0.4]), loop=False), [[0.2, -0.2]])


@pytest.mark.parametrize("text, msg", [   # the messages of the one reader, sim.base.teacher_file
    ("x,rlj3\n0,1\n1,2\n", r"traj\.csv:1: the first column must be the time 't' \(or 'time', 'time_s'\), not 'x'"),
    ("t,rlj9\n0,1\n1,2\n", r"traj\.csv:1: unknown joint 'rlj9' in column 2"),
    ("t,hj1\n0,1\n1,2\n", r"traj\.csv:1: joint 'hj1' is not one of rlj3 llj3"),
    ("t,rlj3,rlj3\n0,1,1\n1,2,2\n", r"traj\.csv:1: joint 'rlj3' named twice \(columns 2 and 3\)"),
    ("t,rlj3\n0,1\n1\n", r"traj\.csv:3: missing column: 1 values for 2 columns \(no rlj3\)"),
    ("t,rlj3\n0,1\n1,abc\n", r"traj\.csv:3: rlj3: 'abc' is not a number"),
    ("t,rlj3\n0,1\n1,nan\n", r"traj\.csv:3: rlj3 is NaN"),
    ("t,rlj3\n0,1\n0,2\n", r"traj\.csv:3: time does not increase: t = 0 s after t = 0 s"),
    ("# only comments\n", r"traj\.csv:1: no header row"),
    ("t,rlj3\n0,1\n", r"traj\.csv:2: too short: 1 data row\(s\); a trajectory needs at least 2"),
    ("# format: cpgwalk-teacher 9\nt,rlj3\n0,1\n1,2\n", r"traj\.csv:1: unknown format 'cpgwalk-teacher 9'"),
])
def test_bad_files_give_one_line_with_the_line_number(tmp_path: Path, text: str, msg: str) -> None:
    p = _write(tmp_path, text)
    with pytest.raises(TrajectoryError, match=msg) as e:
        read_trajectory(p, ["rlj3", "llj3"])
    assert "\n" not in str(e.value)


def test_no_teacher_rules_for_a_trajectory(tmp_path: Path) -> None:
    """A non-uniform step, a value beyond a joint's limit (the world clamps targets), no period, no
    source: a trajectory replays what a teacher file may not be."""
    p = _write(tmp_path, "t,rlj3\n0,0.1\n0.1,5.0\n0.35,0.2\n")
    tr = read_trajectory(p, ["rlj3"])
    assert tr.t.tolist() == [0, 0.1, 0.35] and tr.q[:, 0].tolist() == [0.1, 5.0, 0.2]
    from teachers.teacher_file import TeacherFileError, read_teacher
    with pytest.raises(TeacherFileError, match="outside the joint.s limits"):
        read_teacher(p)


@pytest.mark.parametrize("name", ["t", "time", "time_s"])
def test_the_time_column_takes_the_names_users_write(tmp_path: Path, name: str) -> None:
    p = _write(tmp_path, f"# period: 0.5\n{name},rlj3,llj3\n0,0.1,-0.1\n0.25,0.2,-0.2\n")
    tr = read_trajectory(p, ["rlj3", "llj3"])
    assert tr.joints == ("rlj3", "llj3") and tr.t.tolist() == [0, 0.25] and tr.q.tolist() == [[0.1, -0.1], [0.2, -0.2]]


def test_the_ramp_grows_the_amplitude_around_each_offset() -> None:
    """offset + a(t) (q - offset): the posture from the first step, the swing from 0 to full."""
    from sim.trajectory import Trajectory, ramp_amplitude
    t = np.arange(100) * 0.01
    q = np.stack([0.5 + 0.2 * np.sin(2 * np.pi * t), -0.3 + 0.1 * np.cos(2 * np.pi * t)], axis=1)
    tr = Trajectory(("rlj4", "hj1"), t, q)
    names = ("hj1", "hj2", "rlj4")
    off = tr.offset_targets(names)
    np.testing.assert_allclose(off, [-0.3, 0.0, 0.5], atol=1e-12)   # the means of whole periods
    times = np.array([0.0, 0.25, 0.5, 1.0, 2.0])
    full = tr.targets(names, times)
    got = ramp_amplitude(full, off, times, 1.0)
    np.testing.assert_allclose(got[0], off)                          # t = 0: the posture, no swing
    np.testing.assert_allclose(got[2], off + 0.5 * (full[2] - off))  # half way: half the swing
    np.testing.assert_allclose(got[3:], full[3:])                    # from ramp_s on: the file
    assert got[1, 2] == pytest.approx(0.5 + 0.25 * 0.2)              # rlj4 at 0.25 s: 0.5 + 0.25 * 0.2 sin(pi/2)
    np.testing.assert_array_equal(ramp_amplitude(full, off, times, 0.0), full)


@pytest.mark.parametrize("loop", ["server", "in-step"])
def test_replay_drives_the_named_joints_and_holds_the_rest(tmp_path: Path, loop: str) -> None:
    t = np.arange(0, 1.0, 0.01)
    rows = "\n".join(f"{v:.2f},{0.3 * np.sin(2 * np.pi * v):.6f}" for v in t)
    p = _write(tmp_path, "t,hj1\n" + rows + "\n")
    w = World(WorldOptions(agent_loop=loop))
    tr = read_trajectory(p, w.joint_names)
    from sim.record import Recorder, Recording
    rec = Recorder()
    res = rollout(tr, 2.0, world=w, recorder=rec)
    assert not res.fell
    assert rec.meta is not None
    r = Recording(rec.frames(), rec.meta)
    i = w.model.joint_index("hj1")
    q, tt = r.field("q"), r.field("time")
    # the head yaw follows the file through the servo into a velocity motor that reaches its
    # commanded speed within the step (the head is light): in-step, the first-order filter
    # q += kp dt (target - q); in the server loop the command of step k answers the angle printed
    # after step k-1 (predicted one step on) and moves the joint in step k+1
    target = tr.targets(w.joint_names, tt)[:, i]
    kp, dt = w.options.servo_kp, w.options.dt
    expect, qk, v_prev, v_now = np.empty_like(tt), 0.0, 0.0, 0.0
    for k in range(tt.size):
        if loop == "in-step":
            qk += kp * dt * (target[k] - qk)
        else:
            seen = np.radians(round(np.degrees(expect[k - 1]), 2)) if k else 0.0
            qk += dt * v_now                      # the answer of the previous step acts now
            v_now = min(max(kp * (target[k] - (seen + dt * v_prev)), -6.1395), 6.1395)
            v_prev = v_now
        expect[k] = qk
    assert np.abs(q[:, i] - expect).max() < 2e-3
    assert np.ptp(q[:, i]) > 0.5
    others = np.delete(q, i, axis=1)
    assert np.abs(others).max() < 0.01


def test_the_example_gait_walks() -> None:
    """sim/examples/example_walk6.csv (python -m sim.example_gait) played open-loop for 10 s:
    a regression check of the whole chain (reader, servos, contacts) on a walking robot."""
    w = World()
    tr = read_trajectory(Path(__file__).resolve().parents[2] / "sim" / "examples" / "example_walk6.csv",
                         w.joint_names)
    times = (np.arange(500) + 1) * w.options.dt
    targets = tr.targets(w.joint_names, times) * np.clip(times / 0.5, 0, 1)[:, None]
    r = rollout(targets, 10.0, world=w)
    assert not r.fell
    assert r.distance > 3.0                     # m in 10 s (measured 4.7)
    assert abs(r.lateral) < 1.0
