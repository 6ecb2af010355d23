"""Against a real rcssserver3d (marker `server`: skipped with the reason when none is installed;
`make test-server`). Each test launches its own server in a private network namespace through
`python -m sim.simspark.server` (or `hil --launch-server`), which kills it by PID at the end.

The expectations are the server's own: the recorded protocol facts (T + 0.04 latency, 1 rad/s is
1.15 deg per cycle), the torso pose its monitor streams (ground truth), the referee it runs, the
standing height our simulator gives for the same robot.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.simspark.recordings import REPO_ROOT

pytestmark = pytest.mark.server
FW = REPO_ROOT / "build" / "firmware" / "host" / "cpgwalk-fw"
WALK = REPO_ROOT / "teachers" / "walk6.csv"


def case(name: str, tmp: Path, *extra: str, timeout: float = 300) -> dict:
    out = tmp / f"{name}.json"
    r = subprocess.run([sys.executable, "-m", "sim.simspark.server", "--timeout", str(timeout - 30), "--",
                        sys.executable, "-m", "tests.simspark.server_cases", name, "--out", str(out), *extra],
                       cwd=REPO_ROOT, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "killed" in r.stderr          # the launcher killed its server
    return json.loads(out.read_text())


def hil(tmp: Path, *args: str, timeout: float = 600) -> tuple[subprocess.CompletedProcess[str], dict]:
    if not FW.exists():
        pytest.skip(f"firmware not built: {FW} (make firmware)")
    out = tmp / "run"
    r = subprocess.run([sys.executable, "-m", "hil", *args, "--sim", "simspark", "--launch-server", "--out", str(out),
                        "--no-pictures"], cwd=REPO_ROOT, capture_output=True, text=True, timeout=timeout)
    s = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else {}
    return r, s


def test_a_command_shows_two_cycles_later(tmp_path: Path) -> None:
    d = case("latency", tmp_path)
    assert d["mode"] == "sync"
    rows = {round(t, 2): q for t, q in d["rows"]}
    t = round(d["t_cmd"], 2)
    assert rows[round(t + 0.02, 2)] == pytest.approx(rows[t], abs=0.011)      # not yet: one 0.01 deg print quantum
    step = rows[round(t + 0.04, 2)] - rows[round(t + 0.02, 2)]
    assert step == pytest.approx(math.degrees(1.0 * 0.02), abs=0.05)          # 1 rad/s for one 20 ms step
    later = rows[round(t + 0.06, 2)] - rows[round(t + 0.04, 2)]
    assert later == pytest.approx(math.degrees(0.02), abs=0.05)               # and it keeps the velocity


def test_standing_height_matches_our_simulator(tmp_path: Path) -> None:
    d = case("standing", tmp_path)
    from sim.world import World
    w = World()
    w.reset(settle_s=2.0)
    w.step(50)
    ours = float(w.sensors().torso_pos[2])
    server = d["torso_pos"][2]
    print(f"standing torso height: server {server:.4f} m, ours {ours:.4f} m")
    assert server == pytest.approx(ours, abs=0.003)                 # the soft contacts sink 2-6 mm
    assert d["truth"]["fell"] is False and d["truth"]["referee_moves"] == []
    assert d["settle"]["max_deg"] < 1.0                              # standing straight stays upright


def test_the_clock_is_counted_by_messages(tmp_path: Path) -> None:
    d = case("clock", tmp_path, "--wait", "5")
    print(f"server time {d['t_first']:.2f} .. {d['t_last']:.2f} s; printed steps {d['steps']}")
    assert d["t_first"] > 60                       # it ran unpaced before we connected
    assert d["cycles"] == d["messages"] == 1000 and d["time_gaps"] == 0 and d["time_anomalies"] == 0


def test_the_fast_monitor_reader_agrees_with_the_strict_one(tmp_path: Path) -> None:
    d = case("monitor", tmp_path)
    assert d["torsos"] == 1 and d["full"] >= 1 and d["deltas"] > 50
    assert d["disagree"] == 0, d["first_problem"]


def test_a_short_walk_truth_and_estimate(tmp_path: Path) -> None:
    r, s = hil(tmp_path, "run", "--scenario", "play", "--teacher", str(WALK), "--seconds", "5")
    assert r.returncode == 0, r.stderr[-2000:]
    assert s["pose"] == "truth" and s["ok"]
    tr, est, err = s["truth"], s["estimate"], s["estimate_error"]
    # placed where asked: the lane start for heading 0 (x = -12.5, y = 0), upright, no referee
    assert tr["start"][0] == pytest.approx(-12.5, abs=0.02) and tr["start"][1] == pytest.approx(0.0, abs=0.02)
    assert abs(tr["start"][2]) < 0.5 and tr["referee_moves"] == [] and not tr["fell"]
    assert tr["distance_m"] > 3.5                       # it walks (walk6 on the server: ~1.03 m/s, 1 s of it the blend-in)
    assert s["distance_m"] == pytest.approx(tr["distance_m"], abs=1e-6)    # the summary's distance is the truth
    assert abs(err["distance_pct"]) < 8.0 and abs(err["lateral_m"]) < 0.15 and abs(err["heading_deg"]) < 5.0
    assert est["fell"] is False
    # cycles by message count: run time = ticks x 20 ms, nothing lost
    assert s["sim_seconds"] == pytest.approx(5.0, abs=1e-9) and s["server_time_gaps"] == 0
    assert s["server_cycles"] == s["server_messages"] - 1
    assert "ground truth" in r.stdout and "pose estimate" in r.stdout and "error" in r.stdout
    # settled standing (blend-in on the server): upright before the run
    assert s["settle_tilt"]["max_deg"] < 2.0 and s["settle_tilt"]["slide_m"] < 0.01


def test_a_referee_move_is_reported_and_not_counted(tmp_path: Path) -> None:
    # before kick-off, 1.2 m before the halfway line: the referee moves it out of the other half
    r, s = hil(tmp_path, "run", "--scenario", "play", "--teacher", str(WALK), "--seconds", "8",
               "--play-mode", "BeforeKickOff", "--start=-1.2,3,0")
    assert r.returncode == 1
    err = r.stderr.strip().splitlines()[-1]
    assert err.startswith("hil: error: simulation failed: server: the referee moved the robot") and "not counted" in err
    moves = s["truth"]["referee_moves"]
    assert len(moves) == 1 and moves[0]["jump_m"] > 1.0 and moves[0]["to"][0] < moves[0]["from"][0]
    # what counts is what it walked: the estimate (which cannot see the move) agrees with it
    assert s["truth"]["distance_m"] > 0.3
    assert s["estimate"]["distance_m"] == pytest.approx(s["truth"]["distance_m"], rel=0.15)
    assert not (tmp_path / "run" / "bus.log").exists() and (tmp_path / "run" / "bus.log.failed").exists()


def test_no_stray_server_after_a_run(tmp_path: Path) -> None:
    before = _servers()
    r, _ = hil(tmp_path, "run", "--scenario", "stand", "--seconds", "0.5")
    assert r.returncode == 0, r.stderr[-2000:]
    assert _servers() <= before


def _servers() -> set[int]:
    """PIDs of rcssserver3d processes of this user (those of other engineers are not ours to count)."""
    out = set()
    for p in Path("/proc").iterdir():
        if not p.name.isdigit():
            continue
        try:
            if p.stat().st_uid != os.getuid():
                continue
            exe = (p / "cmdline").read_bytes().split(b"\0")[0]
        except OSError:
            continue
        if exe.endswith(b"rcssserver3d"):
            out.add(int(p.name))
    return out


def test_the_demo_on_the_server_end_to_end(tmp_path: Path) -> None:
    """Learn on our simulator's test stand, carry the parameters over, walk on the server (short)."""
    if not FW.exists():
        pytest.skip(f"firmware not built: {FW} (make firmware)")
    out = tmp_path / "demo"
    r = subprocess.run([sys.executable, "-m", "hil", "demo", "--sim", "simspark", "--launch-server", "--walk-m", "2",
                        "--walk-s", "8", "--starts", "1", "--no-progress", "--out", str(out)],
                       cwd=REPO_ROOT, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    last = r.stdout.strip().splitlines()[-1]
    assert last.startswith("walked ") and "falls 0" in last
    rep = json.loads((out / "demo.json").read_text())
    w = rep["walk"]
    assert w["pose"] == "truth" and w["reached"] and not w["fell"] and w["distance_m"] >= 2.0
    assert abs(w["estimate_error"]["distance_pct"]) < 8.0
    assert w["truth_start"][0] == pytest.approx(-12.5, abs=0.02)       # on the lane
    a = rep["acceptance"]["starts"][0]
    assert a["pose"] == "truth" and a["reached"] and a["distance_m"] >= 2.0
    assert "walk on the server: ground truth (monitor)" in r.stdout
    learn = json.loads((out / "learn" / "summary.json").read_text())
    assert learn.get("sim", "ode") != "simspark"                          # learning stayed on our simulator
