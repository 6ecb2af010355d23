"""python -m sim.simspark against the fake server: summary, picture, exit codes."""
from __future__ import annotations

import subprocess
import sys

from sim.simspark.__main__ import main
from tests.simspark.bounded import run_bounded
from tests.simspark.recordings import REPO_ROOT


def test_demo_runs_and_writes_a_picture(fake_server, tmp_path, capsys) -> None:  # noqa: ANN001
    fs = fake_server(mode="sync")
    png = tmp_path / "demo.png"
    rc, err = run_bounded(lambda: main(["--port", str(fs.port), "--seconds", "2", "--quiet", "--plot", str(png)]), 60)
    assert err is None and rc == 0
    out = capsys.readouterr().out
    assert "mode sync" in out and "0 bad" in out and "pose estimate" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    fs.stop()
    assert fs.errors == []
    # the sinusoid really went to the server: rle3 commands of both signs
    v = [fr.effectors()["rle3"] for fr in fs.frames if fr.effectors()]
    assert max(v) > 0.5 and min(v) < -0.5


def test_demo_reports_a_stalled_server_in_one_line(fake_server, capsys) -> None:  # noqa: ANN001
    fs = fake_server(mode="sync", misbehave="stall", misbehave_at=40)
    rc, err = run_bounded(lambda: main(["--port", str(fs.port), "--seconds", "5", "--quiet", "--timeout", "1"]), 60)
    assert err is None and rc == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "no message from 127.0.0.1" in lines[0]


def test_help() -> None:
    r = subprocess.run([sys.executable, "-m", "sim.simspark", "--help"], cwd=REPO_ROOT, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0 and "--mode" in r.stdout and "rcssserver3d" in r.stdout
