"""Bad input to `python -m hil demo` / `run` / `teachers.walk_eval`: one line, the right exit status,
nothing written. Each is refused before the bus, the simulator or the firmware comes up."""
from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

from sim.bus.protocol import REPO_ROOT

WALK6 = REPO_ROOT / "teachers" / "walk6.csv"


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", *args], cwd=REPO_ROOT, capture_output=True, text=True, timeout=300)


def _one_line(r: subprocess.CompletedProcess) -> str:
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr[-2000:]
    return lines[0]


@pytest.fixture
def posture_list(tmp_path: Path) -> Path:
    p = tmp_path / "posture_list.csv"
    p.write_text(re.sub(r"^# posture: .*$", "# posture: [0.0, -0.25]", WALK6.read_text(), count=1, flags=re.M))
    return p


@pytest.fixture
def fast(tmp_path: Path) -> Path:
    """A 20 Hz teacher, a fine file at 1 ms (50 samples a period), too fast for a 20 ms tick."""
    p = tmp_path / "fast20hz.csv"
    rows = [f"{k * 0.001:.3f},{0.3 + 0.2 * math.sin(2 * math.pi * 20 * k * 0.001):.6f}" for k in range(400)]
    p.write_text("# period: 0.05\n# source: a 20 Hz test teacher\nt,rlj3\n" + "\n".join(rows) + "\n")
    return p


def test_demo_refuses_a_posture_list_before_writing_anything(tmp_path: Path, posture_list: Path) -> None:
    out = tmp_path / "out"
    r = _cli("hil", "demo", "--teacher", str(posture_list), "--out", str(out), "--bus", "udp", "--no-progress")
    assert r.returncode == 2
    assert _one_line(r) == f"hil demo: error: {posture_list}:6: posture: must be an object {{...}}, not a list ([0.0, -0.25])"
    assert not out.exists()


def test_demo_refuses_a_servo_gain_that_diverges(tmp_path: Path) -> None:
    r = _cli("hil", "demo", "--servo-kp", "1e9", "--out", str(tmp_path / "out"), "--no-progress")
    assert r.returncode == 2
    assert _one_line(r) == "hil demo: error: --servo-kp must be in (0, 100) 1/s (kp dt < 2 at the 20 ms step), got 1e+09"


@pytest.mark.parametrize("cmd", ["demo", "run"])
def test_a_teacher_too_fast_for_the_tick_is_refused_with_the_numbers(tmp_path: Path, fast: Path, cmd: str) -> None:
    out = tmp_path / "out"
    extra = ["--scenario", "play"] if cmd == "run" else ["--no-progress"]
    r = _cli("hil", cmd, "--teacher", str(fast), "--out", str(out), "--bus", "udp", *extra)
    assert r.returncode == 2
    prog = "hil demo" if cmd == "demo" else "hil"
    assert _one_line(r) == (f"{prog}: error: {fast}:1: period 0.05 s (20 Hz) is only 2.5 controller ticks of 20 ms; "
                            "the controller needs at least 8 ticks per period (a period of at least 0.16 s at this tick)")
    assert not (out / "bus.log").exists() and not (out / "bus.log.failed").exists()


def test_walk_eval_refuses_the_same_file_in_the_same_words(posture_list: Path) -> None:
    r = _cli("teachers.walk_eval", str(posture_list), "--seconds", "1", "--starts", "1", "--no-progress")
    assert r.returncode == 1
    assert _one_line(r) == f"{posture_list}:6: posture: must be an object {{...}}, not a list ([0.0, -0.25])"
    r = _cli("teachers.walk_eval", str(WALK6), "--servo-kp", "1e9", "--no-progress")
    assert r.returncode == 2 and _one_line(r).startswith("walk_eval: --servo-kp must be in (0, 100) 1/s")
