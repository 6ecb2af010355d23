"""`python -m sim`, the recording file and the pictures made from it."""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from sim.record import Recorder, load_recording
from sim.world import World

REPO = Path(__file__).resolve().parents[2]


def _sim(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "sim", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=300)


def test_recording_roundtrip_is_exact(tmp_path: Path) -> None:
    w = World()
    w.reset()
    rec = Recorder(block_steps=7)          # several blocks, a step call split across them
    w.record(rec)
    w.step(20)
    w.step(3)
    w.record(None)
    w.step(5)                              # not recorded
    assert len(rec) == 23
    path = rec.save(tmp_path / "r.npz")
    r = load_recording(path)
    assert r.frames.tobytes() == rec.frames().tobytes()
    np.testing.assert_allclose(r.field("time"), (np.arange(23) + 1) * 0.02, rtol=0, atol=1e-12)
    assert r.field("body_pos").shape == (23, 23, 3)
    assert r.meta["joint_names"][0] == "hj1" and r.dt == 0.02
    # the last recorded frame is what the world reported after step 23
    w.reset()
    w.step(23)
    assert r.frames[-1].tobytes() == w.frame().tobytes()


def test_help() -> None:
    out = _sim("--help")
    assert out.returncode == 0 and "stand" in out.stdout and "replay" in out.stdout
    out = _sim("replay", "--help")
    assert out.returncode == 0 and "--once" in out.stdout


def test_stand_prints_the_outcome_and_writes_pictures(tmp_path: Path) -> None:
    out = _sim("stand", "--seconds", "2", "--out", str(tmp_path), "--snapshots", "4")
    assert out.returncode == 0, out.stderr
    line = next(l for l in out.stdout.splitlines() if l.startswith("stand:"))
    assert "fell: no" in line and "distance" in line and "heading change" in line
    strip = Image.open(tmp_path / "strip.png").convert("RGB")
    assert strip.size[0] == 4 * strip.size[1] * 300 // 360
    a = np.asarray(strip).reshape(strip.size[1], 4, -1, 3)
    for panel in range(4):
        px = a[:, panel].reshape(-1, 3).astype(int)
        orange = ((px[:, 0] > 150) & (px[:, 1] < 150) & (px[:, 2] < 90)).mean()
        blue = ((px[:, 2] > 120) & (px[:, 0] < 90)).mean()
        assert orange > 0.005 and blue > 0.005, panel    # right and left limbs are in every snapshot
    gif = Image.open(tmp_path / "run.gif")
    assert gif.n_frames == 20                            # 10 fps over 2 s
    assert Image.open(tmp_path / "path.png").size[0] > 300
    assert load_recording(tmp_path / "run.npz").frames.shape[0] == 100


def test_replay_bad_file_is_one_line_and_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("t,rlj3\n0,0.1\n0.1,oops\n")
    out = _sim("replay", str(bad), "--out", str(tmp_path / "o"))
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0 and "bad.csv:3: rlj3: 'oops' is not a number" in out.stderr
    assert not (tmp_path / "o").exists()


def test_replay_runs_a_file(tmp_path: Path) -> None:
    t = np.arange(0, 0.5, 0.01)
    rows = "\n".join(f"{v:.2f},{0.2 * np.sin(4 * np.pi * v):.5f},{-0.2 * np.sin(4 * np.pi * v):.5f}" for v in t)
    f = tmp_path / "arms.csv"
    f.write_text("# a test file\nt,raj1,laj1\n" + rows + "\n")
    out = _sim("replay", str(f), "--seconds", "1", "--out", str(tmp_path / "o"), "--no-pictures")
    assert out.returncode == 0, out.stderr
    assert "replay:" in out.stdout and "fell: no" in out.stdout
    r = load_recording(tmp_path / "o" / "run.npz")
    assert np.ptp(r.field("q")[:, 2]) > 0.2


def test_replay_stops_at_a_fall_and_says_when(tmp_path: Path) -> None:
    """Both hips swung far forward and back at 1 Hz: the robot falls within seconds. The replay
    stops there, says when, and reports the outcome at the fall: the recording ends at that step."""
    t = np.arange(0, 1.0, 0.02)
    swing = [f"{v:.2f},{1.2 * np.sin(2 * np.pi * v):.5f},{1.2 * np.sin(2 * np.pi * v):.5f}" for v in t]
    f = tmp_path / "fall.csv"
    f.write_text("time_s,rlj3,llj3\n" + "\n".join(swing) + "\n")
    out = _sim("replay", str(f), "--seconds", "20", "--ramp", "0", "--out", str(tmp_path / "o"), "--no-pictures")
    assert out.returncode == 0, out.stderr
    m = re.search(r"^sim: the robot fell at (\d+\.\d\d) s; stopped there", out.stdout, re.M)
    assert m, out.stdout
    t_fall = float(m[1])
    assert 0 < t_fall < 20
    assert re.search(rf"^replay: {t_fall:.2f} s simulated: .* fell: yes, at {t_fall:.2f} s$", out.stdout, re.M), out.stdout
    r = load_recording(tmp_path / "o" / "run.npz")
    assert r.field("fallen")[-1] and not r.field("fallen")[:-1].any()
    assert r.field("time")[-1] == pytest.approx(t_fall, abs=0.011)
